"""SIGINT and SIGTERM at 10 points in every phase of a ``bake --save`` rebake
(issue 32: "For each phase, SIGINT and SIGTERM at 10 points in it. The .blend and
maps are a matching pair after every one, and the next bake succeeds.").

N cubes are baked and saved once; then each run rebakes at the other texel size
(0.5 / 0.25 m, so that every map changes size) and gets the signal ``(k + 0.5) / 10``
of the phase's length (measured in a reference run) after the phase's first line,
k = 0..9 (phases and their lines: ``tests/blender/signal_points.py``). After every
run: its exit (0, or 130 / 143 with "cancelled" last and no traceback), whether
the .blend and its maps are a matching pair (each object's layout record against
its map file; nothing but maps and their record in the folder), then the next bake
(in this process, the same command line) and the pair again. Prints one row per
run and a summary per phase and signal.

Run: ``.venv/bin/python bench/bench_signals.py [--objects 40] [--points 10]
[--phases writing save]``
"""
import argparse
import contextlib
import os
import signal
import sys
import tempfile
import time
import pathlib

import _path  # noqa: F401  (registers the package ``shadow_maps``)

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "blender"))

import signal_points as sp  # noqa: E402


def other(texel):
    return 0.25 if texel == 0.5 else 0.5


@contextlib.contextmanager
def quiet():
    """This process's own output (Blender's "Read blend" lines, the next bake's
    progress) to /dev/null; the table goes on :data:`OUT`."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def pair(blend):
    """Whether the .blend and its maps are a matching pair ('' or the mismatch)."""
    try:
        with quiet():
            sp.matching_pair(blend)
        return ""
    except AssertionError as error:
        return str(error) or "mismatch"


def next_bake(blend, texel):
    """The next bake, in this process: (exit code, pair matching)."""
    from shadow_maps.addon import cli
    with quiet():
        rc = cli.main(sp.arguments(blend, texel))
    return rc, not pair(blend)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=40)
    ap.add_argument("--points", type=int, default=10)
    ap.add_argument("--phases", nargs="+", default=[name for name, _ in sp.PHASES])
    args = ap.parse_args(argv)
    import shadow_maps
    shadow_maps.register()
    folder = pathlib.Path(tempfile.mkdtemp(prefix="bench_signals_"))
    texel = 0.5
    with quiet():
        blend = sp.build(folder / "scene" / "s.blend", n=args.objects)
        lengths, run = sp.reference(blend, texel)       # the first bake, measured
    assert not pair(blend)
    print(f"{args.objects} cubes; reference rebake phases (s): "
          + ", ".join(f"{k} {v:.2f}" for k, v in lengths.items()), flush=True)
    print(f"{'phase':<11} {'signal':<7} {'point':>5} {'sent in':<11} {'exit':>4} "
          f"{'pair':<4} {'next bake':<9}", flush=True)
    rows = []
    t0 = time.perf_counter()
    for phase in args.phases:
        for sig in sp.SIGNALS:
            for k in range(args.points):
                texel = other(texel)
                outcome = sp.signal_at(blend, texel, phase, (k + 0.5) / args.points,
                                       lengths[phase], sig)
                bad = sp.problems(outcome, sig)
                mismatch = pair(blend)
                matched = not mismatch
                if mismatch:
                    bad.append(f"pair: {mismatch}")
                if outcome["rc"] != 0:
                    texel = other(texel)                 # the old maps stayed
                texel = other(texel)
                rc, pair_next = next_bake(blend, texel)
                ok = rc == 0 and pair_next
                if not ok:
                    bad.append(f"next bake exit {rc}, pair {pair_next}")
                rows.append((phase, sig, k, outcome, matched, ok, bad))
                print(f"{phase:<11} {signal.Signals(sig).name:<7} {k:>5} "
                      f"{outcome['where']:<11} {outcome['rc']:>4} {'yes' if matched else 'NO':<4} "
                      f"{'ok' if ok else 'FAILED':<9} {'; '.join(bad)}", flush=True)
                if bad:
                    print(outcome["output"][-1500:], flush=True)
    print(f"\n{len(rows)} runs in {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"{'phase':<11} {'signal':<7} {'runs':>4} {'cancelled':>9} {'exit 0':>6} "
          f"{'landed in the phase':>19} {'pairs':>5} {'next ok':>7}")
    for phase in args.phases:
        for sig in sp.SIGNALS:
            mine = [r for r in rows if r[0] == phase and r[1] == sig]
            print(f"{phase:<11} {signal.Signals(sig).name:<7} {len(mine):>4} "
                  f"{sum(r[3]['rc'] == 128 + sig for r in mine):>9} "
                  f"{sum(r[3]['rc'] == 0 for r in mine):>6} "
                  f"{sum(r[3]['where'] == phase for r in mine):>19} "
                  f"{sum(r[4] for r in mine):>5} {sum(r[5] for r in mine):>7}")
    failed = [r for r in rows if r[6]]
    print(f"\nproblems: {len(failed)}")
    shadow_maps.unregister()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
