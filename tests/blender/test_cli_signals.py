"""Signals and interrupted rebakes on the command line (issue 32, findings 3, 4, 5, 11).

A ``bake --save`` is rebaked at another texel size and SIGINT or SIGTERM arrives at
points in every phase of the run (``signal_points.py``: start-up, scene read, layout,
direct, visible, writing, save, exit). After every one: exit 0, or 130 / 143 with one "cancelled" line and no traceback or
segfault; the .blend and the maps beside it are a matching pair (every object's
layout record names the page sizes its map file has); no temporary file, backup
or journal is left; and the next bake succeeds.
"""
import subprocess

import pytest

import signal_points as sp

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier


def test_sigint_and_sigterm_in_every_phase_leave_a_matching_pair(tmp_path):
    """Both signals at two points (a quarter and three quarters) of every phase of the
    run (``signal_points.PHASES``: start-up, scene read, layout, direct, visible,
    writing, save, exit; the full 10 points per phase: ``bench/bench_signals.py``)."""
    blend = sp.build(tmp_path / "scene" / "s.blend")
    lengths, _ = sp.reference(blend, 0.5)
    old = sp.matching_pair(blend)
    outcomes = {}
    texel = 0.5
    for phase, _ in sp.PHASES:
        for sig in sp.SIGNALS:
            for fraction in (0.25, 0.75):
                texel = 0.25 if texel == 0.5 else 0.5
                outcome = sp.signal_at(blend, texel, phase, fraction, lengths[phase], sig)
                assert not sp.problems(outcome, sig), (phase, sig, fraction,
                                                       outcome["output"][-2000:])
                sizes = sp.matching_pair(blend)
                outcomes[phase, sig, fraction] = (outcome["rc"], outcome["where"],
                                                  sizes != old)
                old = sizes
                if outcome["rc"]:
                    texel = 0.25 if texel == 0.5 else 0.5        # the old maps stayed
    codes = {rc for rc, _, _ in outcomes.values()}
    assert {130, 143} <= codes, outcomes                     # both signals cancelled a run
    landed = {where for _, where, _ in outcomes.values()}
    assert {"layout", "direct", "writing", "save"} <= landed, outcomes
    again = subprocess.run(sp.command(blend, 0.25), capture_output=True, text=True,
                           timeout=120)
    assert again.returncode == 0, again.stderr[-2000:]
    sp.matching_pair(blend)


def test_a_second_bake_of_the_same_file_refuses_with_one_line(tmp_path):
    """Finding 11: while another run holds a .blend's bake lock (taken here as a
    ``bake --save`` takes it), a ``bake --save`` of the file exits 1 with one line and
    writes nothing; once it is free the bake runs and its maps match its .blend."""
    from shadow_maps.addon import cli_guard
    blend = sp.build(tmp_path / "scene" / "s.blend")
    before = sorted(p.name for p in blend.parent.iterdir())
    with cli_guard.bake_lock(str(blend)):
        second = subprocess.run(sp.command(blend, 0.5), capture_output=True, text=True,
                                timeout=120)
    assert second.returncode == 1, second.stderr[-2000:]
    lines = [l for l in second.stderr.splitlines() if l.startswith("shadow_maps:")]
    assert len(lines) == 1 and "being baked by another run" in lines[0], second.stderr
    assert sorted(p.name for p in blend.parent.iterdir()) == before
    again = subprocess.run(sp.command(blend, 0.5), capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr[-2000:]
    sp.matching_pair(blend)
