"""World light (addon/world.py, core/environment.py) in real Blender, against Cycles.

Every scene is built of closed slabs (thick walls): a map holds one side of a face,
and a thin wall under an open sky is lit on both sides.
"""
import math
import pathlib
import time

import bpy
import numpy as np
import pytest

from shadow_maps.addon import bake_session, scene_io, world as addon_world
from shadow_maps.core import environment as env_mod

ROOT = pathlib.Path(__file__).resolve().parents[2]
import render_compare as rc  # noqa: E402
import build_samples as bs  # noqa: E402
from helpers import hdri_image, set_world, slab, window_room_shell

GREY = (0.5, 0.5, 0.5)


def counts_of_data():
    return (len(bpy.data.scenes), len(bpy.data.objects), len(bpy.data.cameras),
            len(bpy.data.images), len(bpy.data.worlds))


# ---------------------------------------------------------------- reading the world --


def test_world_kinds(empty_scene):
    """Black / missing / diffuse-invisible worlds give nothing; a plain Background its
    colour x strength; a world with nodes plugged in is rendered."""
    scene = empty_scene
    scene.world = None
    assert addon_world.world_environment(scene) is None
    set_world(scene, (0.0, 0.0, 0.0))
    assert addon_world.world_environment(scene) is None
    w = set_world(scene, (0.2, 0.4, 0.6), 2.0)
    env = addon_world.world_environment(scene)
    assert env.radiance is None
    np.testing.assert_allclose(env.color, [0.4, 0.8, 1.2], rtol=1e-6)
    w.cycles_visibility.diffuse = False
    assert addon_world.world_environment(scene) is None


def test_rendered_map_layout_and_nothing_left_behind(empty_scene):
    """The world rendered by Cycles (Texture Coordinate > Generated = the direction)
    matches `environment.pixel_directions` (cosine > 0.999 at every pixel of a 64 x 32
    map: the pixels' mean direction is within their half-diagonal, 2.8 degrees, of the
    centre's); the temporary scene, camera, image and Render Result are gone after."""
    scene = empty_scene
    w = set_world(scene)
    tree = w.node_tree
    coords = tree.nodes.new("ShaderNodeTexCoord")
    tree.links.new(coords.outputs["Generated"], tree.nodes["Background"].inputs["Color"])
    before = counts_of_data()
    m = addon_world.render_world(w, size=(64, 32), samples=16)
    assert counts_of_data() == before
    assert bpy.data.images.get("Render Result") is None
    d = m / np.linalg.norm(m, axis=2, keepdims=True)
    cos = (d * env_mod.pixel_directions(32, 64)).sum(axis=2)
    assert cos.min() > 0.999


# ------------------------------------------------------------------ scenes --
def open_box_scene(scene):
    """An open-topped box (2 x 2 m inside, 1 m high, 0.1 m slabs) under a uniform grey world."""
    set_world(scene, GREY, 1.0)
    white = bs.diffuse_material("White", (0.8, 0.8, 0.8))
    t = 0.1
    slab("Floor", (-1 - t, -1 - t, -t), (1 + t, 1 + t, 0.0), white, scene)
    slab("Wall -x", (-1 - t, -1 - t, 0.0), (-1, 1 + t, 1.0), white, scene)
    slab("Wall +x", (1, -1 - t, 0.0), (1 + t, 1 + t, 1.0), white, scene)
    slab("Wall -y", (-1, -1 - t, 0.0), (1, -1, 1.0), white, scene)
    slab("Wall +y", (-1, 1, 0.0), (1, 1 + t, 1.0), white, scene)
    bs.add_camera(scene, (0.0, -1.8, 2.6), (0.0, 0.1, 0.0), lens=30.0, sensor=36.0)
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.08
    return scene


def window_room_scene(scene):
    """A 3 x 3 x 2.4 m room of 0.1 m slabs with a 1 x 1 m window in its +x wall, lit only
    through it by an HDRI with a small sun, rotated 20 degrees by the mapping; the sun
    patch lies on the middle of the floor (a floor-wall junction under the sun shows the
    maps' own limit there, a texel-wide dark band, not the world's light)."""
    w = set_world(scene)
    tree = w.node_tree
    tex = tree.nodes.new("ShaderNodeTexEnvironment")
    tex.image = hdri_image()
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(20.0))
    coords = tree.nodes.new("ShaderNodeTexCoord")
    tree.links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
    tree.links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    tree.links.new(tex.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    window_room_shell(scene)
    bs.add_camera(scene, (-1.2, 1.2, 2.2), (0.2, -0.6, 0.0), lens=18.0, sensor=36.0)
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.05
    return scene


def sky_scene(scene):
    """A 6 x 6 m ground slab with two boxes under Blender's Sky Texture (Nishita, sun
    disc at 15 degrees, 2 degrees wide: with the default 0.55 degrees the boxes' shadow
    edges are sharper than 0.1 m texels show)."""
    w = set_world(scene)
    tree = w.node_tree
    sky = tree.nodes.new("ShaderNodeTexSky")
    sky.sun_rotation = math.radians(60.0)
    sky.sun_size = math.radians(2.0)
    tree.links.new(sky.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    grey = bs.diffuse_material("Grey", (0.6, 0.6, 0.6))
    red = bs.diffuse_material("Red", (0.7, 0.25, 0.2))
    slab("Ground", (-3, -3, -0.1), (3, 3, 0.0), grey, scene)
    slab("Box", (-0.8, -0.5, 0.0), (0.2, 0.5, 0.6), red, scene)
    slab("Pillar", (0.8, 0.6, 0.0), (1.2, 1.0, 1.4), grey, scene)
    bs.add_camera(scene, (0.0, -4.5, 3.5), (0.0, 0.3, 0.0), lens=24.0, sensor=36.0)
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.1
    return scene


def _bake(scene, indirect):
    scene.shadow_maps.indirect = indirect
    t0 = time.perf_counter()
    assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
    return time.perf_counter() - t0


def _compare(scene, label, indirect, samples, size=64):
    seconds = _bake(scene, indirect)
    rmse, mean, count = rc.baked_vs_cycles(scene, size, samples=samples,
                                           max_bounces=64 if indirect else 0, emitters=())
    share = scene.shadow_maps.last_bake_world_share
    print(f"\n{label} {'full' if indirect else 'direct'}: bake {seconds:.1f} s, world "
          f"{100 * share:.1f} %, Eevee(baked) vs Cycles {samples} spp: RMSE "
          f"{100 * rmse:.2f} % over {count} px, mean {np.round(100 * mean, 2)} %")
    return rmse, mean, count


@pytest.mark.slow
def test_open_box_under_a_uniform_world_matches_cycles(empty_scene):
    """(a) Direct and full bakes within the issue's 3 % relative RMSE and 1 % per channel
    of Cycles path tracing (measured: direct 1.29 %, +0.06 %; full 1.82 %, -0.72 %).  Closed form: the irradiance the bake's own input gives at
    the floor centre (emitters and triangles as the session read them) is
    pi L 4 B3(1, 1, 1) (Howell), the sky seen through the opening, within 0.3 % over
    64 points (mean; shadow-ray noise 0.5 % RMS per point, see the core test)."""
    from closed_forms import howell_b3
    from shadow_maps.core import direct, visibility
    scene = open_box_scene(empty_scene)
    session = bake_session.BakeSession(bpy.context, scene_io.target_objects(bpy.context, 'ALL'))
    try:
        tracer = visibility.build(session.scene_data["triangles"])
        rng = np.random.default_rng(0)
        P = np.column_stack([1e-3 * rng.normal(size=(64, 2)), np.zeros(64)])
        E = direct.direct_irradiance(P, np.tile([0.0, 0.0, 1.0], (64, 1)), session.emitters,
                                     tracer)[0]
    finally:
        session.cancel()
    exact = math.pi * GREY[0] * 4 * howell_b3(1.0, 1.0, 1.0)
    assert E.mean(axis=0) == pytest.approx([exact] * 3, rel=0.003)
    rmse, mean, count = _compare(scene, "open box", False, samples=256)
    assert count > 300
    assert rmse < 0.03 and np.all(np.abs(mean) < 0.01)
    rmse, mean, count = _compare(scene, "open box", True, samples=512)
    assert rmse < 0.03 and np.all(np.abs(mean) < 0.01)


@pytest.mark.slow
def test_window_room_lit_by_an_hdri_matches_cycles(empty_scene):
    """(b) A room lit only through a window by an equirectangular HDRI made here (a small
    bright sun on a dim sky, rotated by a Mapping node): direct and full within 3 % RMSE
    and 1 % per channel of Cycles.  The full comparison renders 32 px at 4096 samples
    (the same Cycles time as 64 px at 1024): there two references of different seeds
    differ by 2.4 % RMSE, 1.7 % each, where at 64 px and 1024 samples they differed by
    4.9 %, 3.5 % each, above the bound whatever the maps.  Measured: direct 1.79 %, mean
    -0.48 / -0.45 / -0.43 %; full 2.45 %, -1.00 / -0.99 / -0.98 % (64 px, 1024
    samples: 3.71 %, -1.06 %; before the sun's own penumbra pass 4.01 %, -1.51 %;
    before the solver's stop test counted landing light 4.17 %, -2.61 %; 14.9 %, -5.7 %
    before the mask and filtering fixes of render_compare.py).  With the elements one
    texel in from the faces' borders (`element_grid.EDGE_NODES`): full 2.42 %, -0.78 /
    -0.76 / -0.76 %.  Direct light alone lights few pixels above the comparison's 2 %
    of the brightest (the sun patch, the reveals: 252)."""
    scene = window_room_scene(empty_scene)
    direct = _compare(scene, "window room", False, samples=512)
    full = _compare(scene, "window room", True, samples=4096, size=32)
    for (rmse, mean, count), least in ((direct, 200), (full, 600)):
        assert count > least
        assert rmse < 0.03 and np.all(np.abs(mean) < 0.01)


@pytest.mark.slow
def test_ground_under_the_sky_texture_matches_cycles(empty_scene):
    """(c) A ground with two boxes under the Nishita sky and its sun disc: direct and full
    within 3 % RMSE and 1 % per channel of Cycles (measured: direct 1.24 %, mean -0.04 /
    -0.06 / -0.07 %; full 1.34 %, +0.01 / -0.03 / -0.06 %; earlier 1.73 % and 1.83 %;
    before the comparison's
    mask was traced through the render's own square frame and Eevee showed the maps
    without anisotropic filtering, 3.4 % and 2.99 %)."""
    scene = sky_scene(empty_scene)
    direct = _compare(scene, "sky", False, samples=1024)
    full = _compare(scene, "sky", True, samples=512)
    for rmse, mean, count in (direct, full):
        assert count > 300
        assert np.all(np.abs(mean) < 0.01)
        assert rmse < 0.03


@pytest.mark.slow
def test_lamps_and_world_bake_the_sum_of_the_two_apart(empty_scene):
    """Direct light of a lamp and the world together is, texel by texel, the sum of the
    two baked apart, within float32 rounding (the maps are float32).  Edge Samples 1:
    which texels take their footprint's mean depends on the total light, by design."""
    from shadow_maps.addon import results
    scene = open_box_scene(empty_scene)
    scene.shadow_maps.texel_size = 0.1
    scene.shadow_maps.edge_samples = 1
    scene.shadow_maps.indirect = False
    lamp = bpy.data.lights.new("Lamp", 'POINT')
    lamp.energy, lamp.shadow_soft_size = 200.0, 0.1
    lamp_obj = bpy.data.objects.new("Lamp", lamp)
    scene.collection.objects.link(lamp_obj)
    lamp_obj.location = (0.3, 0.2, 0.7)

    def maps():
        assert bpy.ops.shadow_maps.bake() == {'FINISHED'}
        out = {}
        for obj in scene_io.target_objects(bpy.context, 'ALL'):
            image = results.baked_image(obj)
            px = np.empty(image.size[0] * image.size[1] * 4, np.float32)
            image.pixels.foreach_get(px)
            out[obj.name] = px.reshape(-1, 4)[:, :3].astype(np.float64)
        return out
    both = maps()
    share = scene.shadow_maps.last_bake_world_share
    scene.shadow_maps.use_world = False
    lamp_only = maps()
    assert scene.shadow_maps.last_bake_world_share == 0.0
    scene.shadow_maps.use_world = True
    lamp_obj.hide_render = True
    world_only = maps()
    assert 0.05 < share < 0.95
    for name in both:
        total = lamp_only[name] + world_only[name]
        np.testing.assert_allclose(both[name], total, rtol=2e-6, atol=1e-7)


def test_the_estimate_counts_the_world(empty_scene):
    """The pre-bake estimate adds the sky rays' time per texel for a world that lights
    the scene, and the map's rendering for one that is not one colour; nothing for a
    black world or with World Light off (and nothing is rendered to tell)."""
    from shadow_maps.addon import estimates
    scene = open_box_scene(empty_scene)
    settings = scene.shadow_maps
    objects = scene_io.target_objects(bpy.context, 'ALL')

    def seconds():
        return estimates.summary(objects, settings, workers=2)[1]
    images = len(bpy.data.images)
    uniform = seconds()
    settings.use_world = False
    none = seconds()
    settings.use_world = True
    texels = estimates.estimate_texels(objects, settings)
    assert uniform - none == pytest.approx(texels * estimates.WORLD_SECONDS / 2, rel=1e-6)
    set_world(scene, (0.0, 0.0, 0.0))
    assert seconds() == pytest.approx(none)
    window_room_scene(scene)                     # an Environment Texture: a map
    assert estimates.world_kind(settings) == 'MAP'
    assert len(bpy.data.images) == images + 1    # its HDRI, nothing rendered
