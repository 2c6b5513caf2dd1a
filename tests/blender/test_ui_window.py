"""The add-on in a real window (issue 35): Debian's Blender 4.3 under Xvfb, driven
with real clicks and keys by scripts/ui_window.py; needs the root that
scripts/ui_env.sh builds (.ui-root/, as root), skipped without it."""
import json
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier

ROOT = pathlib.Path(__file__).resolve().parents[2]
UI_ROOT = pathlib.Path(os.environ.get("SHADOW_MAPS_UI_ROOT", ROOT / ".ui-root"))


def _absent():
    if not (UI_ROOT / ".done").is_file():
        return f"no Blender 4.3 window root in {UI_ROOT}: run 'bash scripts/ui_env.sh' as root"
    if os.geteuid() != 0 or shutil.which("chroot") is None:
        return "the window root needs root and chroot"
    return None


@pytest.mark.skipif(_absent() is not None, reason=_absent() or "")
def test_panel_bake_progress_esc_live_baked_clear_in_a_real_window(tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "ui_window.py"),
                             str(tmp_path)], capture_output=True, text=True, timeout=1500)
    print(result.stdout[-4000:])
    report = json.loads((tmp_path / "results.json").read_text())
    failed = [c for c in report["checks"] if not c["ok"]]
    assert not failed, failed
    names = {c["check"] for c in report["checks"]}
    for step in ("panel labels on screen", "progress bar shown",
                 "Esc during the direct pass leaves no bake",
                 "viewport changed from live to baked", "Live: the view as before the bake",
                 "Baked: the baked view again", "Clear: live view, no bake left",
                 "no Python error in the window", "no error in the window's reports",
                 "redraw under 5 ms with 100k triangles"):
        assert step in names, step
    assert result.returncode == 0
    assert len(report["shots"]) >= 8
