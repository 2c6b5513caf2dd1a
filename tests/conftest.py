"""Make the checkout importable as the package ``shadow_maps``.

The repository root *is* the extension package, whatever the clone's folder is
called, so the tests load it under its real name from the checkout.
"""
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
sys.path.insert(0, str(ROOT / "scripts"))
sys.path.insert(0, str(ROOT / "tests"))        # dask_farm: a farm of real processes
from checkout import alias_checkout  # noqa: E402

alias_checkout()
