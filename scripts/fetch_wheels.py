"""Download the wheels that blender_manifest.toml lists into ./wheels/.

Each wheel's platform and Python tags are read from its file name, so the
manifest is the one list to edit. Wheels already present are kept.
"""
import pathlib
import subprocess
import sys
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def wheel_spec(filename):
    """Return (name==version, python_version, abi, platform) from a wheel name."""
    stem = filename[:-len(".whl")]
    name, version, python_tag, abi_tag, platform_tag = stem.split("-")[:5]
    # pure-Python wheels (py3-none-any): ask for Blender's Python, so that pip's
    # Requires-Python check sees 3.11
    python_version = python_tag[2:] if python_tag.startswith("cp") else "3.11"
    return f"{name}=={version}", python_version, abi_tag, platform_tag.split(".")[0]


def fetch(dest=ROOT / "wheels"):
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    dest.mkdir(exist_ok=True)
    for entry in manifest.get("wheels", []):
        path = ROOT / entry
        if path.exists():
            continue
        requirement, python_version, abi, platform = wheel_spec(path.name)
        subprocess.run(
            [sys.executable, "-m", "pip", "download", "-q", "--disable-pip-version-check",
             "--no-deps", "--only-binary=:all:", "--python-version", python_version,
             "--implementation", "cp", "--abi", abi, "--platform", platform,
             "-d", str(dest), requirement], check=True)
        if not path.exists():
            sys.exit(f"fetch_wheels: pip did not produce {path.name}")
        print(f"fetch_wheels: {path.name}")
    return dest


if __name__ == "__main__":
    fetch()
