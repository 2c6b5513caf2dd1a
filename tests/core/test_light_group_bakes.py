"""Light groups (core/light_groups.py): per-group bakes on the full bake's layout
that add up to the full bake, each close to its own plain bake."""
import time

import numpy as np

from shadow_maps.core import bake, executors, indirect, light_groups
from shadow_maps.core import visibility

from inputs import light_group_room  # noqa: E402  (tests/core helper)
import pytest

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier


def _full(bi, tracer, ex, keep=None):
    res = bake.bake(bi, ex)
    return res, _indirect_pages(bi, res, tracer, keep=keep)


def _indirect_pages(bi, res, tracer, full=None, keep=None):
    """The indirect pass's pages; ``full``: share its factors (`share_factors`)."""
    ind = indirect.Indirect(bi, res, tracer, threshold=0.01)
    if full is not None:
        assert light_groups.share_factors(ind, full)
    for _ in ind.steps():
        pass
    if keep is not None:
        keep.append(ind)
    return ind.pages()


def test_groups_add_up_to_the_full_bake_and_each_is_its_own_light():
    bi, eg, tg = light_group_room()
    tracer = visibility.build(bi.triangles)
    with executors.SerialExecutor() as ex:
        t0 = time.perf_counter()
        keep = []
        res, full = _full(bi, tracer, ex, keep)
        t_full = time.perf_counter() - t0
        gen = light_groups.bake_groups(
            bi, res, eg, tg, lambda gi: bake.bake(gi, ex),
            lambda gi, r: _indirect_pages(gi, r, tracer, full=keep[0]))
        t0 = time.perf_counter()
        try:
            while True:
                next(gen)
        except StopIteration as stop:
            got = stop.value
        t_groups = time.perf_counter() - t0
        assert sorted(got) == ["lamp", "panel"]
        pages, stats = light_groups.normalize(full, [got["lamp"], got["panel"]])
        # each group's plain bake (its own layout decisions are the same here: no back
        # faces) differs from its normalized share by the decision noise only
        own = {}
        for g in ("lamp", "panel"):
            gi = light_groups.group_input(bi, eg, tg, g)
            own[g] = _full(gi, tracer, ex)[1]
    print(f"full {t_full:.2f} s, two groups {t_groups:.2f} s, "
          f"max |sum/full - 1| {stats['max_ratio_error']:.2e}, rms {stats['rms_ratio_error']:.2e}, unowned {stats['unowned']}")
    for p, F in enumerate(full):
        S = pages[0][p].astype(np.float64) + pages[1][p]
        # float32 rounding of each share: a few ulp of the full value
        np.testing.assert_allclose(S[..., :3], F[..., :3], rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(pages[0][p][..., 3], F[..., 3])
    assert stats["unowned"] == 0
    # the plain per-group bakes' sum against the full bake: their own sampling
    # decisions (edge samples, penumbra rays, shot order); measured max 8.0 %, rms below
    assert stats["max_ratio_error"] < 0.15 and stats["rms_ratio_error"] < 0.02
    for k, g in enumerate(("lamp", "panel")):
        for p, F in enumerate(full):
            a, b = pages[k][p][..., :3], own[g][p][..., :3]
            lit = F[..., 3] > 0
            # whole-page mean within 1 %, and the group carries real light
            assert b[lit].sum() > 0.02 * F[..., :3][lit].sum()
            assert abs(a[lit].sum() / b[lit].sum() - 1.0) < 0.01
    # the lamp is bluish, the panel warm: the groups really hold their own light
    lamp, panel = (np.concatenate([p[..., :3][p[..., 3] > 0] for p in pages[k]])
                   for k in (0, 1))
    assert lamp[:, 2].sum() > lamp[:, 0].sum() and panel[:, 0].sum() > panel[:, 2].sum()
