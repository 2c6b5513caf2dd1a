"""Node.js tools of the glTF tests: the Khronos validator, three.js in headless
Chromium (``scripts/setup.sh`` installs the npm packages into ``.node/``).

Each tool's absence is a skip with its reason, never a pass."""
import json
import os
import pathlib
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
NODE_MODULES = pathlib.Path(os.environ.get("SHADOW_MAPS_NODE_MODULES",
                                           ROOT / ".node" / "node_modules"))
WEB = ROOT / "tests" / "web"


def _node():
    node = shutil.which("node")
    if node is None:
        pytest.skip("node (Node.js) is not installed: apt-get install nodejs")
    return node


def _package(name):
    if not (NODE_MODULES / name / "package.json").is_file():
        pytest.skip(f"npm package {name} is not in {NODE_MODULES}: run scripts/setup.sh")


def chromium():
    """The Chromium binary (skip when absent)."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("chromium is not installed: apt-get install -y chromium")


def run_node(script, *args, timeout=120):
    env = dict(os.environ, NODE_PATH=str(NODE_MODULES))
    result = subprocess.run([_node(), str(WEB / script), *map(str, args)],
                            capture_output=True, text=True, env=env, timeout=timeout)
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def validate(path):
    """The Khronos glTF validator's report of ``path`` (a dict)."""
    _package("gltf-validator")
    return json.loads(run_node("validate.cjs", path))


def errors(report):
    return [m for m in report["issues"]["messages"] if m["severity"] == 0]


def render_three(glb, png, size, lightmap=False):
    """Render ``glb``'s first camera with three.js in headless Chromium into ``png``
    (``size`` x ``size``, no antialiasing, no tone mapping, sRGB output; ``lightmap``:
    MOZ_lightmap put on the materials' lightMap); returns the page's report (three.js
    revision, colour space, console lines)."""
    browser = chromium()
    _package("three")
    _package("playwright-core")
    extra = ["lightmap"] if lightmap else []
    return json.loads(run_node("render.cjs", glb, png, size, browser, *extra, timeout=180))
