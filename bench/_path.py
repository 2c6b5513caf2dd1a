"""Import the checkout as the package ``shadow_maps`` (see scripts/checkout.py).

Benchmarks run as plain scripts (``.venv/bin/python bench/bench_x.py``); importing
this module first makes ``import shadow_maps.core...`` load the working tree and
``import scenes`` the procedural scenes of ``sample_blends/``.
"""
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
sys.path.insert(0, str(ROOT / "sample_blends"))   # scenes: the procedural scenes
from checkout import alias_checkout  # noqa: E402

alias_checkout()
