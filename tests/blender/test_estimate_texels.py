"""One estimate (issue 35): the texels the panel and the command line announce are
the texels the bake then computes, within 10 %, on the samples."""
import warnings

import bpy
import numpy as np
import pytest

from shadow_maps.addon import bake_session, estimates, scene_io

#: (sample builder, texel size in metres) of the direct-only bakes.
SAMPLES = (("build_cornell_box", 0.05), ("build_sun_room", 0.1), ("build_light_types", 0.1))


def _targets(scene, texel):
    settings = scene.shadow_maps
    settings.objects, settings.texel_size, settings.indirect = 'ALL', texel, False
    return scene_io.target_objects(bpy.context, 'ALL', bakeable=True)


@pytest.mark.parametrize("builder, texel", SAMPLES)
@pytest.mark.slow
def test_estimate_is_the_baked_texel_count_within_ten_percent(builder, texel):
    """The estimate (the CLI's: ``exact``) against the bake's progress total (the
    map vertices of the direct pass) and the texels baked (back faces of thin
    surfaces included, announced as a bound), in a bake that raises on any numpy
    warning."""
    import build_samples
    scene = getattr(build_samples, builder)()
    objects = _targets(scene, texel)
    estimate, open_texels = estimates.estimate_counts(objects, scene.shadow_maps, exact=True)
    with warnings.catch_warnings(), np.errstate(all='raise'):
        warnings.simplefilter("error")
        session = bake_session.BakeSession(bpy.context, objects, workers=1)
        for _ in session.steps():
            pass
        total = session.total
        session.finish()
    baked = scene.shadow_maps.last_bake_texels
    print(f"\n{builder} at {texel} m: estimate {estimate:,} (+ up to {open_texels:,} on "
          f"back faces), progress total {total:,}, baked {baked:,}")
    assert abs(total - estimate) <= 0.1 * total
    # the maps: the direct pass's map vertices (their cells clipped to the faces:
    # a few fewer) and the back faces of open surfaces lit on both sides
    assert 0.9 * estimate <= baked <= 1.1 * (estimate + open_texels)


@pytest.mark.slow
def test_atrium_estimate_is_the_direct_pass_texel_count_within_ten_percent():
    """The atrium of the scale bench (50 objects, 50k polygons) at 10 cm: the CLI's
    estimate against the progress total of the bake (its layout only: no light)."""
    import build_samples
    scene = build_samples.build_atrium()
    objects = _targets(scene, 0.1)
    estimate, _ = estimates.estimate_counts(objects, scene.shadow_maps, exact=True)
    session = bake_session.BakeSession(bpy.context, objects, workers=1)
    for _ in session.steps():
        if session.phase != 'LAYOUT':
            break
    total = session.total
    session.cancel()
    print(f"\natrium at 0.1 m: estimate {estimate:,}, progress total {total:,}")
    assert total > 400_000 and abs(total - estimate) <= 0.1 * total
