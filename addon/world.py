"""The scene's world -> ``core.environment.Environment`` (Cycles semantics).

`world_environment(scene, warnings)` returns the world's light as the bake sees
it, or None when the world does not light a Cycles render's diffuse surfaces
(no world, a black one, world Ray Visibility > Diffuse off):

* a Background node with nothing plugged into it (Blender's default grey
  world), or a world without nodes: one colour, ``colour x strength``;
* anything else (an Environment Texture with its mapping, the Sky Texture
  with its sun disc, mixes and sums of backgrounds): Cycles renders the world
  alone into an equirectangular map (`render_world`: a temporary scene that
  holds only a panoramic camera, `MAP_SIZE` pixels, `MAP_SAMPLES` samples, box
  filter of one pixel, so each pixel is the mean radiance over its rectangle
  and a sun disc keeps its energy); measured on Blender 4.5's default Nishita
  sky, the map's irradiance on an upward plane is within 0.1 % of Cycles' own
  (36.81 vs 36.82 W/m^2 red).  The temporary scene, camera and files are
  removed whatever happens.

A world that cannot be rendered falls back to its Background node's colour x
strength, with a warning naming the node plugged into it; a Light Path node
(a world that differs between camera and diffuse rays) is warned about: the
map shows what the camera sees.
"""
import math
import os
import shutil
import tempfile

import bpy
import numpy as np

from ..core import environment as _env

__all__ = ["world_environment", "render_world", "MAP_SIZE", "MAP_SAMPLES"]

#: Equirectangular map (width, height) of a world that is not one colour.
MAP_SIZE = (1024, 512)
#: Cycles samples per map pixel (16 to 256 gave the sky's irradiance within 0.2 %).
MAP_SAMPLES = 1024
#: ... adaptive: at least this many, more where the noise is above `MAP_NOISE`.
MAP_MIN_SAMPLES = 16
MAP_NOISE = 0.002
#: The panoramic camera's rotation that gives `core.environment`'s layout
#: (row 0 the zenith, the centre column +X), checked in tests/blender/test_world.py.
CAMERA_ROTATION = (math.pi / 2, 0.0, -math.pi / 2)


def _output(tree):
    outs = [n for n in tree.nodes if n.bl_idname == 'ShaderNodeOutputWorld'
            and getattr(n, "target", 'ALL') in ('ALL', 'CYCLES')]
    active = [n for n in outs if n.is_active_output]
    return (active or outs or [None])[0]


def _source(socket):
    """The node feeding ``socket`` (through reroutes), or None."""
    while socket.is_linked:
        link = socket.links[0]
        if not link.is_valid or getattr(link, "is_muted", False):
            return None
        node = link.from_node
        if node.bl_idname != 'NodeReroute':
            return node
        socket = node.inputs[0]
    return None


def _plain_colour(node):
    c = node.inputs["Color"].default_value
    return np.array(c[:3], np.float64) * float(node.inputs["Strength"].default_value)


def _reading(world):
    """How the bake reads ``world``, nothing rendered: ``(kind, tree, node)``, kind
    None (no diffuse light), 'UNIFORM' (``node`` a plain Background, or ``tree``
    None: the world's colour) or 'MAP' (to be rendered; ``node`` feeds its output)."""
    if world is None:
        return None, None, None
    vis = getattr(world, "cycles_visibility", None)
    if vis is not None and not getattr(vis, "diffuse", True):
        return None, None, None
    tree = world.node_tree if getattr(world, "use_nodes", True) else None
    if tree is None:
        return 'UNIFORM', None, None
    out = _output(tree)
    node = _source(out.inputs["Surface"]) if out is not None else None
    if node is None:
        return None, tree, None
    if (node.bl_idname == 'ShaderNodeBackground' and not node.inputs["Color"].is_linked
            and not node.inputs["Strength"].is_linked):
        return 'UNIFORM', tree, node
    return 'MAP', tree, node


def world_kind(world):
    """'MAP' (rendered into a map), 'UNIFORM' (one colour) or None (no world light)
    for ``world``, as :func:`world_environment` reads it; nothing is rendered."""
    kind, tree, node = _reading(world)
    if kind == 'UNIFORM':
        colour = world.color[:3] if tree is None else _plain_colour(node)
        return kind if np.any(np.asarray(colour) > 0) else None
    return kind


def world_environment(scene, warnings=None):
    """``Environment`` of ``scene``'s world, or None (see the module doc).

    ``warnings`` (list) gets a line for what is approximated.
    """
    warnings = [] if warnings is None else warnings
    world = scene.world
    kind, tree, node = _reading(world)
    if kind is None:
        return None
    if kind == 'UNIFORM':
        colour = np.array(world.color[:3], np.float64) if tree is None else _plain_colour(node)
        return _uniform(colour, world.name)
    for n in tree.nodes:
        if n.bl_idname == 'ShaderNodeLightPath' and any(s.is_linked for s in n.outputs):
            warnings.append(f"World '{world.name}': node '{n.name}' (Light Path) makes the "
                            "world differ between rays; the bake uses what the camera sees")
    try:
        radiance = render_world(world)
    except Exception as error:           # noqa: BLE001 -- any failure: the fallback
        bg = next((n for n in tree.nodes if n.bl_idname == 'ShaderNodeBackground'), None)
        feeder = _source(bg.inputs["Color"]) if bg is not None else None
        what = feeder.name if feeder is not None else (bg.name if bg is not None else node.name)
        warnings.append(f"World '{world.name}': could not be rendered ({error}); node "
                        f"'{what}' is taken as its Background colour")
        return _uniform(_plain_colour(bg), world.name) if bg is not None else None
    if not np.any(radiance > 0):
        return None
    return _env.Environment(radiance=radiance, name=world.name)


def _uniform(colour, name):
    colour = np.maximum(colour, 0.0)
    if not np.any(colour > 0):
        return None
    return _env.Environment(color=colour, name=name)


def render_world(world, size=MAP_SIZE, samples=MAP_SAMPLES):
    """(H, W, 3) float32 equirectangular radiance of ``world`` (row 0 the zenith),
    rendered by Cycles in a temporary scene that is removed afterwards."""
    W, H = int(size[0]), int(size[1])
    had_result = bpy.data.images.get("Render Result") is not None
    folder = tempfile.mkdtemp(prefix="shadow_maps_world_")
    scene = cam_data = cam = image = None
    try:
        scene = bpy.data.scenes.new("Shadow Maps World")
        scene.world = world
        r = scene.render
        r.engine = 'CYCLES'
        r.resolution_x, r.resolution_y, r.resolution_percentage = W, H, 100
        r.film_transparent = False
        r.use_compositing = False
        r.use_sequencer = False
        r.image_settings.file_format = 'OPEN_EXR'
        r.image_settings.color_depth = '32'
        r.image_settings.color_mode = 'RGB'
        scene.view_settings.view_transform = 'Standard'
        scene.view_settings.look = 'None'
        scene.view_settings.exposure = 0.0
        scene.view_settings.gamma = 1.0
        c = scene.cycles
        c.device = 'CPU'
        c.samples = int(samples)
        # pixels of uniform radiance stop at the minimum; a sun disc's edge pixels
        # (its energy) take up to ``samples``
        c.use_adaptive_sampling = True
        c.adaptive_min_samples = MAP_MIN_SAMPLES
        c.adaptive_threshold = MAP_NOISE
        c.use_denoising = False
        c.pixel_filter_type = 'BOX'
        c.filter_width = 1.0
        c.sample_clamp_direct = 0.0
        c.sample_clamp_indirect = 0.0
        c.seed = 0
        cam_data = bpy.data.cameras.new("Shadow Maps World")
        cam_data.type = 'PANO'
        if hasattr(cam_data, "panorama_type"):
            cam_data.panorama_type = 'EQUIRECTANGULAR'
        else:                                                   # before Blender 4.0
            cam_data.cycles.panorama_type = 'EQUIRECTANGULAR'
        cam = bpy.data.objects.new("Shadow Maps World", cam_data)
        scene.collection.objects.link(cam)
        cam.rotation_euler = CAMERA_ROTATION
        scene.camera = cam
        path = os.path.join(folder, "world.exr")
        r.filepath = path
        bpy.ops.render.render(write_still=True, scene=scene.name)
        image = bpy.data.images.load(path, check_existing=False)
        px = np.empty(W * H * 4, np.float32)
        image.pixels.foreach_get(px)
        return np.ascontiguousarray(px.reshape(H, W, 4)[::-1, :, :3])
    finally:
        if image is not None:
            bpy.data.images.remove(image)
        if cam is not None:
            bpy.data.objects.remove(cam)
        if cam_data is not None:
            bpy.data.cameras.remove(cam_data)
        if scene is not None:
            bpy.data.scenes.remove(scene)
        if not had_result:
            result = bpy.data.images.get("Render Result")
            if result is not None:
                bpy.data.images.remove(result)
        shutil.rmtree(folder, ignore_errors=True)
