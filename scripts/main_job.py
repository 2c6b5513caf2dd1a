"""The main job: build the sample scenes and bake the Cornell box headless.

    .venv/bin/python scripts/main_job.py [out_dir]

Writes into ``out_dir`` (default ``out/``): the sample .blend files, the Cornell
box baked and saved with its maps beside it (``shadow_maps/Scene/*.exr``),
copies of the maps in ``maps/``, ``cornell_box_preview.png`` rendered by Eevee
from the baked maps, and ``cornell_box.glb``, the baked box as glTF (unlit form:
any glTF viewer shows it; ``docs/gltf.md``).
"""
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main(out_dir="out"):
    out = pathlib.Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    python = sys.executable
    subprocess.run([python, str(ROOT / "sample_blends" / "build_samples.py"), str(out)],
                   check=True)
    result = subprocess.run(
        [python, str(ROOT / "scripts" / "shadow_maps_cli.py"), "bake",
         str(out / "cornell_box.blend"), "--texel-size", "0.01", "--atlas", "scene", "--save",
         "--out", str(out / "maps"), "--preview", str(out / "cornell_box_preview.png")])
    if result.returncode:
        return result.returncode
    result = subprocess.run(
        [python, str(ROOT / "scripts" / "shadow_maps_cli.py"), "export-gltf",
         str(out / "cornell_box.blend"), str(out / "cornell_box.glb")])
    if result.returncode:
        return result.returncode
    print(f"main job: glTF {out / 'cornell_box.glb'}")
    print(f"main job: maps in {out / 'maps'}, preview {out / 'cornell_box_preview.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:2]))
