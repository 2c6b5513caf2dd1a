"""Direct light of every Blender emitter kind against real Cycles bakes.

Each test builds a small scene (a 2 m receiver plane with UVs = its xy
scaled to [0, 1], one emitter, mostly a blocker for a penumbra), Cycles
bakes DIFFUSE with pass filter {DIRECT, COLOR} into a 32x32 float image
twice (two seeds), and compares with ``albedo * E / pi`` from
``core.direct.direct_irradiance``.

Cycles' bake jitters its samples around the texel centre.  Measured on a
hard (point light) shadow edge, 256 and 1024 samples: a box of 0.5 texel
fits best (NRMSE 1.2 %; a full-texel box 3.2 %, a tent of one texel 1.5 %,
Blackman-Harris 1.5 px 1.7 %, the bare centre 5.6 %), so ours is the mean
over a grid of sub-texel points spanning half a texel (3x3, or 8x8 where
the shadows are hard).  Texels crossed by a hard edge still differ by a few
per cent (the footprint model is not exact); everywhere else the agreement
is limited by Cycles' noise.  Metrics (printed as a table at the end):

* ``nrmse``: RMS(ours - cycles) / RMS(cycles) over all texels (<= 2 %);
* ``lit``: RMS of the relative error over fully lit texels (ours unoccluded
  there, value > 5 % of the maximum, spot mask not partial) (<= 0.5 %);
* ``noise``: Cycles' own relative noise on ``lit`` texels, estimated from
  the two seeds (|a - b| / 2 is the error of their mean); the sample
  counts are chosen so that it stays below about a third of the ``lit``
  tolerance.
"""
import math

import bpy
import numpy as np
import pytest

from shadow_maps.addon import scene_lights
from shadow_maps.core import direct
from shadow_maps.core import visibility

pytestmark = pytest.mark.slow      # the whole file: out of the fast tier

W = 32                # texels per side
SIZE = 2.0            # receiver plane side (m), centred at the origin, z = 0
ALBEDO = 0.8
SUB = 3               # sub-texel grid for the box filter
FOOTPRINT = 0.5       # width (texels) of Cycles' bake jitter box, measured (see module doc)
LIT_TOL = 0.005
NRMSE_TOL = 0.02
RESULTS = {}


# --------------------------------------------------------------------------
# scene helpers
# --------------------------------------------------------------------------

def _cycles(scene):
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.world = None


def _material(name, albedo=None, emission=None):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    for n in list(nt.nodes):
        if n.type != "OUTPUT_MATERIAL":
            nt.nodes.remove(n)
    out = nt.nodes["Material Output"]
    if emission is not None:
        color, strength = emission
        node = nt.nodes.new("ShaderNodeEmission")
        node.inputs["Color"].default_value = (*color, 1.0)
        node.inputs["Strength"].default_value = strength
    else:
        node = nt.nodes.new("ShaderNodeBsdfDiffuse")
        node.inputs["Color"].default_value = (albedo, albedo, albedo, 1.0)
        node.inputs["Roughness"].default_value = 0.0
    nt.links.new(node.outputs[0], out.inputs["Surface"])
    return mat


def _mesh_object(name, verts, faces, mat):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(v) for v in verts], [], faces)
    me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def _receiver():
    h = SIZE / 2
    mat = _material("receiver", albedo=ALBEDO)
    ob = _mesh_object("receiver", [(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)],
                      [(0, 1, 2, 3)], mat)
    me = ob.data
    uv = me.uv_layers.new(name="UVMap")
    for li, loop in enumerate(me.loops):
        co = me.vertices[loop.vertex_index].co
        uv.data[li].uv = ((co.x + h) / SIZE, (co.y + h) / SIZE)
    img = bpy.data.images.new("bake", W, W, float_buffer=True, alpha=False)
    img.colorspace_settings.name = "Non-Color"
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = img
    mat.node_tree.nodes.active = tex
    return ob, img


def _blocker(center, half=0.15, z_tilt=0.0):
    cx, cy, cz = center
    v = [(cx - half, cy - half, cz - z_tilt), (cx + half, cy - half, cz + z_tilt),
         (cx + half, cy + half, cz + z_tilt), (cx - half, cy + half, cz - z_tilt)]
    return _mesh_object("blocker", v, [(0, 1, 2, 3)], _material("blocker", albedo=0.5))


def _light(kind, location, rotation=(0, 0, 0), scale=(1, 1, 1), **props):
    data = bpy.data.lights.new("light", kind)
    for k, v in props.items():
        setattr(data, k, v)
    ob = bpy.data.objects.new("light", data)
    ob.location, ob.rotation_euler, ob.scale = location, rotation, scale
    bpy.context.scene.collection.objects.link(ob)
    return ob


def _bake(receiver, img, samples, seed):
    scene = bpy.context.scene
    scene.cycles.samples = samples
    scene.cycles.seed = seed
    scene.render.bake.margin = 0
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    receiver.select_set(True)
    bpy.context.view_layer.objects.active = receiver
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "COLOR"}, margin=0,
                        use_clear=True)
    return np.array(img.pixels[:], dtype=np.float64).reshape(W, W, 4)[..., :3]


def _scene_triangles(depsgraph):
    tris = []
    for inst in depsgraph.object_instances:
        ob = inst.object
        if ob.type != "MESH":
            continue
        me = ob.to_mesh()
        me.calc_loop_triangles()
        co = np.array([v.co[:] for v in me.vertices])
        M = np.array(inst.matrix_world)
        co = co @ M[:3, :3].T + M[:3, 3]
        idx = np.array([t.vertices[:] for t in me.loop_triangles])
        tris.append(co[idx])
        ob.to_mesh_clear()
    return np.concatenate(tris)


def _texel_points(sub=SUB):
    """Sub-texel receiver points (W, W, sub*sub, 3); [row = v, col = u]."""
    c = (np.arange(W) + 0.5) / W
    o = ((np.arange(sub) + 0.5) / sub - 0.5) * FOOTPRINT / W
    u = (c[:, None] + o[None, :]).reshape(-1)                 # (W*sub,)
    X, Y = np.meshgrid(u * SIZE - SIZE / 2, u * SIZE - SIZE / 2)
    P = np.stack([X, Y, np.zeros_like(X)], -1)                # (W*sub, W*sub, 3)
    P = P.reshape(W, sub, W, sub, 3).transpose(0, 2, 1, 3, 4).reshape(W, W, sub * sub, 3)
    return P


def _ours(emissive=None, quality=1.0, sub=SUB):
    dg = bpy.context.evaluated_depsgraph_get()
    emitters = scene_lights.scene_emitters(dg)
    if emissive is not None:
        tris, rad = emissive
        emitters += scene_lights.mesh_emitters(tris, rad)
    tracer = visibility.build(_scene_triangles(dg))
    P = _texel_points(sub).reshape(-1, 3)
    N = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    front, back = direct.direct_irradiance(P, N, emitters, tracer, quality=quality)
    free, _ = direct.direct_irradiance(P, N, emitters, None, quality=quality)
    rad = (ALBEDO * front / math.pi).reshape(W, W, sub * sub, 3)
    unocc = (ALBEDO * free / math.pi).reshape(W, W, sub * sub, 3)
    lit = np.all(rad == unocc, axis=(2, 3))
    return rad.mean(axis=2), lit, (ALBEDO * back / math.pi), emitters


def _compare(kind, samples, emissive=None, exact_mask=None, receiver=None, sub=SUB):
    ob, img = receiver
    a = _bake(ob, img, samples, seed=1)
    b = _bake(ob, img, samples, seed=2)
    ref = 0.5 * (a + b)
    ours, lit, back, emitters = _ours(emissive, sub=sub)
    assert emitters, "no emitter found"
    assert np.all(back == 0), "nothing may reach the receiver's back"
    y, r = ours[..., 0], ref[..., 0]                           # grey: channel 0 (+ checks)
    nrmse = math.sqrt(np.mean((ours - ref) ** 2)) / math.sqrt(np.mean(ref ** 2))
    sel = lit & (y > 0.05 * y.max())
    if exact_mask is not None:
        sel &= exact_mask(ours)
    rel = (y[sel] - r[sel]) / y[sel]
    lit_err = math.sqrt(np.mean(rel ** 2))
    noise = math.sqrt(np.mean(((a[..., 0] - b[..., 0])[sel] / (2 * y[sel])) ** 2))
    RESULTS[kind] = dict(nrmse=nrmse, lit=lit_err, bias=float(np.mean(rel)), noise=noise,
                         n_lit=int(sel.sum()), samples=samples)
    assert sel.sum() >= 30, f"{kind}: only {sel.sum()} fully lit texels"
    assert nrmse <= NRMSE_TOL, f"{kind}: NRMSE {nrmse:.4f}"
    assert lit_err <= LIT_TOL, f"{kind}: fully lit relative RMS {lit_err:.4f} (noise {noise:.4f})"
    assert noise <= LIT_TOL / 2, f"{kind}: Cycles noise {noise:.4f} too high to judge"


@pytest.fixture
def scene(empty_scene):
    _cycles(empty_scene)
    return empty_scene


@pytest.fixture(scope="module", autouse=True)
def table(request):
    yield
    if RESULTS:
        lines = ["", "emitters vs Cycles 4.5 (32x32 texels, albedo 0.8, DIFFUSE direct+color)",
                 f"{'kind':<28}{'samples':>8}{'NRMSE':>9}{'lit RMS':>9}{'lit bias':>10}"
                 f"{'noise':>8}{'n lit':>7}"]
        for k, v in RESULTS.items():
            lines.append(f"{k:<28}{v['samples']:>8}{100 * v['nrmse']:>8.3f}%"
                         f"{100 * v['lit']:>8.3f}%{100 * v['bias']:>9.3f}%"
                         f"{100 * v['noise']:>7.3f}%{v['n_lit']:>7}")
        cap = request.config.pluginmanager.getplugin("capturemanager")
        if cap is not None:
            with cap.global_and_fixture_disabled():
                print("\n".join(lines), flush=True)
        else:
            print("\n".join(lines))


# --------------------------------------------------------------------------
# one test per kind
# --------------------------------------------------------------------------

def test_emissive_mesh_two_sided(scene):
    rec = _receiver()
    # emitter quad at z = 0.9 facing *up* (away from the plane): lights it from its back
    q = np.array([(-0.35, -0.25, 0.9), (0.35, -0.25, 0.9), (0.35, 0.3, 0.9), (-0.35, 0.3, 0.9)])
    color, strength = (1.0, 0.6, 0.3), 4.0
    _mesh_object("emitter", q, [(0, 1, 2, 3)], _material("emit", emission=(color, strength)))
    _blocker((0.2, 0.1, 0.45))
    tris = q[[[0, 1, 2], [0, 2, 3]]]
    rad = np.tile(np.array(color) * strength, (2, 1))
    _compare("mesh quad (back side)", 1024, emissive=(tris, rad), receiver=rec)
    # colour: channels scale with the emission colour
    ours, *_ = _ours((tris, rad))
    np.testing.assert_allclose(ours[..., 1], 0.6 * ours[..., 0], rtol=1e-12)


def test_point_soft_falloff(scene):
    rec = _receiver()
    _light("POINT", (0.2, -0.1, 0.8), energy=60.0, shadow_soft_size=0.25)   # soft falloff on
    _blocker((0.1, 0.0, 0.4))
    _compare("point r=0.25 soft falloff", 2048, receiver=rec)


def test_point_sphere(scene):
    rec = _receiver()
    _light("POINT", (-0.2, 0.1, 0.7), energy=60.0, shadow_soft_size=0.3,
           use_soft_falloff=False)
    _blocker((-0.1, 0.0, 0.35))
    _compare("point r=0.3 sphere", 2048, receiver=rec)


def test_point_radius_zero(scene):
    rec = _receiver()
    _light("POINT", (0.3, 0.2, 1.0), energy=80.0, shadow_soft_size=0.0, color=(1, 0.8, 0.5))
    _blocker((0.1, 0.0, 0.5))
    _compare("point r=0", 256, receiver=rec, sub=8)


def _spot_exact(em_list, P=None):
    """Texels where the spot mask is 0 or 1 over the whole emitter and footprint."""
    def fn(ours):
        e = em_list[0]
        pts = _texel_points(2)
        # corners of the texel footprint and the light's extent
        d = pts - e.position
        dist = np.linalg.norm(d, axis=-1)
        th = np.arccos(np.clip((d / dist[..., None]) @ e.direction, -1, 1))
        spread = np.arctan2(e.radius, dist) + 1.5 * SIZE / W / dist
        c0 = math.cos(0.5 * e.spot_size)
        inner = math.acos(c0 + (1 - c0) * e.spot_blend)
        ok = (th.max(-1) + spread.max(-1) < inner) | (th.min(-1) - spread.max(-1) > 0.5 * e.spot_size)
        return ok
    return fn


def test_spot_radius_blend(scene):
    rec = _receiver()
    _light("SPOT", (0.1, 0.0, 1.0), rotation=(math.radians(15), 0, 0), energy=100.0,
           shadow_soft_size=0.1, spot_size=math.radians(90), spot_blend=0.25)
    _blocker((0.1, -0.1, 0.5))
    dg = bpy.context.evaluated_depsgraph_get()
    ems = scene_lights.scene_emitters(dg)
    _compare("spot r=0.1 blend 0.25", 2048, receiver=rec, exact_mask=_spot_exact(ems))


def test_spot_radius_zero_sphere_model(scene):
    rec = _receiver()
    _light("SPOT", (-0.1, 0.1, 0.9), rotation=(0, math.radians(-20), 0), energy=100.0,
           shadow_soft_size=0.0, spot_size=math.radians(90), spot_blend=0.15)
    _blocker((0.0, 0.1, 0.45))
    dg = bpy.context.evaluated_depsgraph_get()
    ems = scene_lights.scene_emitters(dg)
    _compare("spot r=0 blend 0.15", 256, receiver=rec, exact_mask=_spot_exact(ems), sub=8)


@pytest.mark.parametrize("shape,size,size_y,rot,scale", [
    ("SQUARE", 0.6, 0.6, (0, 0, 0), (1, 1, 1)),
    ("RECTANGLE", 0.8, 0.3, (0.3, 0.0, 0.5), (1.5, 0.8, 1.0)),
    ("DISK", 0.6, 0.6, (0.0, 0.2, 0.0), (1, 1, 1)),
    ("ELLIPSE", 0.8, 0.4, (0.2, 0.1, 0.0), (1, 1, 1)),
])
def test_area(scene, shape, size, size_y, rot, scale):
    rec = _receiver()
    _light("AREA", (0.1, 0.05, 0.9), rotation=rot, scale=scale, energy=40.0, shape=shape,
           size=size, size_y=size_y)
    _blocker((0.05, 0.0, 0.45), half=0.12)
    _compare(f"area {shape.lower()}", 1024, receiver=rec)


def test_area_unnormalized_exposure_color(scene):
    rec = _receiver()
    ob = _light("AREA", (0.0, 0.0, 0.8), scale=(2.0, 0.5, 1.0), energy=5.0,
                shape="RECTANGLE", size=0.5, size_y=0.4, color=(0.9, 0.5, 0.2))
    ob.data.normalize = False
    ob.data.exposure = 0.5
    ob.data.diffuse_factor = 0.7            # Cycles ignores it (measured)
    _compare("area unnormalized+exposure", 512, receiver=rec)


def test_sun_angle(scene):
    rec = _receiver()
    _light("SUN", (0, 0, 3), rotation=(math.radians(35), 0, math.radians(20)), energy=4.0,
           angle=math.radians(10))
    _blocker((0.0, 0.0, 0.4), half=0.2)
    _compare("sun angle 10deg", 512, receiver=rec)


def test_scene_emitters_filters(scene):
    """Zero energy, diffuse-invisible and render-hidden lights are skipped; instances and
    viewport-hidden lights are kept (Cycles' bake uses render visibility)."""
    a = _light("POINT", (0, 0, 1), energy=0.0)
    b = _light("POINT", (0, 0, 1), energy=10.0)
    b.visible_diffuse = False
    c = _light("POINT", (0, 0, 1), energy=10.0)
    c.hide_render = True
    d = _light("SPOT", (0, 0, 1), energy=10.0)
    coll = bpy.data.collections.new("lamps")
    e = bpy.data.objects.new("lamp", bpy.data.lights.new("lamp", "POINT"))
    coll.objects.link(e)
    e.location = (1, 0, 0)
    for x in (0.0, 3.0):
        inst = bpy.data.objects.new(f"inst{x}", None)
        inst.instance_type = "COLLECTION"
        inst.instance_collection = coll
        inst.location = (x, 0, 2)
        scene.collection.objects.link(inst)
    # hidden in the viewport only: Cycles still bakes with it (measured); shadowless
    f = _light("AREA", (0, 0, 3), energy=5.0)
    f.hide_viewport = True
    f.data.use_shadow = False
    # in a collection disabled for renders: Cycles ignores it
    off = bpy.data.collections.new("off")
    scene.collection.children.link(off)
    off.hide_render = True
    off.objects.link(bpy.data.objects.new("g", bpy.data.lights.new("g", "SUN")))
    dg = bpy.context.evaluated_depsgraph_get()
    ems = scene_lights.scene_emitters(dg)
    kinds = sorted(x.kind for x in ems)
    assert kinds == ["AREA", "POINT", "POINT", "SPOT"], [x.name for x in ems]
    pos = sorted(tuple(np.round(x.position, 6)) for x in ems if x.kind == "POINT")
    assert pos == [(1.0, 0.0, 2.0), (4.0, 0.0, 2.0)]
    area = ems[[x.kind for x in ems].index("AREA")]
    assert not area.cast_shadow and area.position[2] == pytest.approx(3.0)
    np.testing.assert_allclose(ems[[x.kind for x in ems].index("SPOT")].color,
                               10.0 / (4 * math.pi))
