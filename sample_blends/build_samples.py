"""Build the sample scenes as .blend files (Blender as a Python module).

    .venv/bin/python sample_blends/build_samples.py [out_dir]

Writes ``cornell_box.blend`` (the published Cornell box geometry and albedos,
light radiance 17 12 4), ``sun_room.blend`` (a room lit by a sun through a
window plus an area light) and ``light_types.blend`` (one of each Blender light
type and an emissive mesh) and ``atrium.blend`` (the procedural architectural
scene of ``atrium.py``, the scale bench's) into ``out_dir`` (default: this folder).
Geometry comes from ``scenes.py`` (beside this file); the world is black, so all light is the
scene's own.
"""
import math
import pathlib
import sys

import bpy
import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def _core_scenes():
    import scenes
    return scenes


# Cornell box albedos (linear RGB) and the light's radiance.
CORNELL_COLORS = {
    "white": (0.725, 0.71, 0.68), "red": (0.63, 0.065, 0.05), "green": (0.14, 0.45, 0.091)}
CORNELL_LIGHT_RADIANCE = (17.0, 12.0, 4.0)
CORNELL_GROUP_COLOR = {"floor": "white", "ceiling": "white", "back_wall": "white",
                       "left_wall": "red", "right_wall": "green", "short_block": "white",
                       "tall_block": "white"}


def reset():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    world = bpy.data.worlds.new("Black")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    scene.world = world
    scene.render.resolution_x = scene.render.resolution_y = 256
    scene.view_settings.view_transform = 'Standard'
    return scene


def diffuse_material(name, color):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    specular = bsdf.inputs.get("Specular IOR Level") or bsdf.inputs.get("Specular")
    specular.default_value = 0.0
    mat.diffuse_color = (*color, 1.0)
    return mat


def emission_material(name, radiance):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.remove(nodes["Principled BSDF"])
    emission = nodes.new("ShaderNodeEmission")
    strength = max(radiance)
    emission.inputs["Color"].default_value = (*[c / strength for c in radiance], 1.0)
    emission.inputs["Strength"].default_value = strength
    mat.node_tree.links.new(emission.outputs["Emission"], nodes["Material Output"].inputs["Surface"])
    return mat


def mesh_object(name, triangles, material, collection, merge_quads=True):
    """One object from (T, 3, 3) triangles, welding identical vertices."""
    tris = np.asarray(triangles, np.float64)
    points, inverse = np.unique(tris.reshape(-1, 3), axis=0, return_inverse=True)
    faces = inverse.reshape(-1, 3)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(points.tolist(), [], faces.tolist())
    mesh.materials.append(material)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    if merge_quads:
        import bmesh
        bm = bmesh.new()
        bm.from_mesh(mesh)
        bmesh.ops.join_triangles(bm, faces=bm.faces, angle_face_threshold=math.radians(1.0),
                                 angle_shape_threshold=math.radians(180.0))
        bm.to_mesh(mesh)
        bm.free()
    return obj


def add_camera(scene, location, target, lens=35.0, sensor=25.0):
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens, cam_data.sensor_width, cam_data.sensor_fit = lens, sensor, 'HORIZONTAL'
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = location
    direction = np.subtract(target, location)
    import mathutils
    cam.rotation_euler = mathutils.Vector(direction).to_track_quat('-Z', 'Y').to_euler()
    scene.camera = cam
    return cam


def build_cornell_box():
    """The Cornell box in metres, z up (published data rotated: x, -z, y)."""
    scene = reset()
    scenes = _core_scenes()
    cb = scenes.cornell_box()
    to_blender = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], np.float64).T * 0.001
    materials = {k: diffuse_material(f"Cornell {k}", c) for k, c in CORNELL_COLORS.items()}
    light_mat = emission_material("Cornell light", CORNELL_LIGHT_RADIANCE)
    for g, name in enumerate(cb.names):
        tris = cb.triangles[cb.groups == g] @ to_blender
        mat = light_mat if name == "light" else materials[CORNELL_GROUP_COLOR[name]]
        mesh_object(name, tris, mat, scene.collection)
    add_camera(scene, (0.278, 0.8, 0.273), (0.278, -0.2795, 0.273), lens=35.0, sensor=25.0)
    return scene


def _wall_with_window(x0, x1, z0, z1, y, hole):
    """Quads (as triangle pairs) of a wall in the plane y, facing -y, with a hole."""
    hx0, hx1, hz0, hz1 = hole
    rects = [(x0, hx0, z0, z1), (hx1, x1, z0, z1), (hx0, hx1, z0, hz0), (hx0, hx1, hz1, z1)]
    tris = []
    for a, b, c, d in rects:
        p = [[a, y, c], [a, y, d], [b, y, d], [b, y, c]]
        tris += [[p[0], p[1], p[2]], [p[2], p[3], p[0]]]
    return np.array(tris, np.float64)


def build_sun_room():
    """A 5 x 4 x 2.8 m room with a window in the +y wall, a sun through it and an area light."""
    scene = reset()
    scenes = _core_scenes()
    white = diffuse_material("Plaster", (0.8, 0.8, 0.8))
    wood = diffuse_material("Wood", (0.45, 0.3, 0.18))
    room = scenes.box((0.0, 0.0, 0.0), (5.0, 4.0, 2.8), n=1, inward=True)
    # drop the +y wall of the box and rebuild it with a window
    normals = scenes.triangle_normals(room)
    centres = room.mean(axis=1)
    keep = ~((normals[:, 1] < -0.5) & (centres[:, 1] > 3.9))
    mesh_object("Room", room[keep], white, scene.collection)
    wall = _wall_with_window(0.0, 5.0, 0.0, 2.8, 4.0, (1.5, 3.5, 0.9, 2.2))
    mesh_object("Window wall", wall, white, scene.collection)
    mesh_object("Table", scenes.box((2.0, 1.5, 0.0), (3.2, 2.3, 0.75)), wood, scene.collection)
    sun = bpy.data.lights.new("Sun", 'SUN')
    sun.energy, sun.angle = 3.0, math.radians(2.0)
    sun_obj = bpy.data.objects.new("Sun", sun)
    scene.collection.objects.link(sun_obj)
    sun_obj.rotation_euler = (math.radians(-55.0), 0.0, math.radians(20.0))
    area = bpy.data.lights.new("Ceiling light", 'AREA')
    area.shape, area.size, area.size_y, area.energy = "RECTANGLE", 1.2, 0.6, 30.0
    area_obj = bpy.data.objects.new("Ceiling light", area)
    scene.collection.objects.link(area_obj)
    area_obj.location = (2.5, 1.2, 2.78)
    add_camera(scene, (0.4, 0.4, 1.7), (3.0, 3.0, 0.8), lens=20.0, sensor=36.0)
    return scene


def build_light_types():
    """A floor and blocks lit by one light of each Blender type and an emissive mesh."""
    scene = reset()
    scenes = _core_scenes()
    grey = diffuse_material("Grey", (0.7, 0.7, 0.7))
    floor = scenes.quad_grid((-6.0, -3.0, 0.0), (12.0, 0.0, 0.0), (0.0, 6.0, 0.0))
    mesh_object("Floor", floor, grey, scene.collection)
    lights = [
        ("Point", 'POINT', dict(energy=60.0, shadow_soft_size=0.1), (-5.0, 0.0, 1.2), (0, 0, 0)),
        ("Spot", 'SPOT', dict(energy=150.0, shadow_soft_size=0.05, spot_size=math.radians(50.0),
                              spot_blend=0.3), (-3.0, 0.0, 1.5), (0, 0, 0)),
        ("Area square", 'AREA', dict(energy=40.0, shape='SQUARE', size=0.5), (-1.0, 0.0, 1.0), (0, 0, 0)),
        ("Area rectangle", 'AREA', dict(energy=40.0, shape='RECTANGLE', size=0.8, size_y=0.3),
         (1.0, 0.0, 1.0), (0, 0, 0)),
        ("Area disk", 'AREA', dict(energy=40.0, shape='DISK', size=0.5), (3.0, 0.0, 1.0), (0, 0, 0)),
        ("Area ellipse", 'AREA', dict(energy=40.0, shape='ELLIPSE', size=0.8, size_y=0.3),
         (5.0, 0.0, 1.0), (0, 0, 0)),
        ("Sun", 'SUN', dict(energy=0.5, angle=math.radians(5.0)), (0.0, 0.0, 5.0),
         (math.radians(30.0), 0.0, math.radians(20.0))),
    ]
    for k, (name, kind, props, location, rotation) in enumerate(lights):
        data = bpy.data.lights.new(name, kind)
        for key, value in props.items():
            setattr(data, key, value)
        obj = bpy.data.objects.new(name, data)
        scene.collection.objects.link(obj)
        obj.location, obj.rotation_euler = location, rotation
        block = scenes.box((location[0] - 0.15, -0.15, 0.0), (location[0] + 0.15, 0.15, 0.3))
        mesh_object(f"Block {k}", block, grey, scene.collection)
    glow = emission_material("Glow", (4.0, 3.0, 2.0))
    panel = scenes.quad_grid((-1.0, 2.0, 0.6), (2.0, 0.0, 0.0), (0.0, 0.0, 0.4))
    mesh_object("Emissive panel", panel, glow, scene.collection)
    add_camera(scene, (0.0, -9.0, 6.0), (0.0, 0.0, 0.0), lens=30.0, sensor=36.0)
    return scene


def polygon_object(name, part, material, collection):
    """One object from an ``atrium.Part`` (polygons in world space), in bulk."""
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(part.points))
    mesh.vertices.foreach_set("co", part.points.astype(np.float32).ravel())
    mesh.loops.add(len(part.indices))
    mesh.loops.foreach_set("vertex_index", part.indices.astype(np.int32))
    n = len(part.offsets) - 1
    mesh.polygons.add(n)
    mesh.polygons.foreach_set("loop_start", part.offsets[:-1].astype(np.int32))
    mesh.polygons.foreach_set("loop_total", np.diff(part.offsets).astype(np.int32))
    mesh.polygons.foreach_set("use_smooth", np.full(n, part.smooth))
    mesh.update(calc_edges=True)
    mesh.validate(verbose=False)
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    return obj


def build_atrium(detail=1.0):
    """The procedural atrium of ``atrium.py`` (about 100,000 triangles in 50 objects):
    a sun through the roof opening, a rectangular area light and a point light."""
    import atrium
    scene = reset()
    sc = atrium.atrium(detail)
    mats = {k: diffuse_material(k.title(), c) for k, c in atrium.COLORS.items()}
    for part in sc.parts:
        polygon_object(part.name, part, mats[part.color], scene.collection)
    for light in sc.lights:
        data = bpy.data.lights.new(light.name, light.kind)
        for key, value in light.props.items():
            setattr(data, key, value)
        obj = bpy.data.objects.new(light.name, data)
        scene.collection.objects.link(obj)
        obj.location, obj.rotation_euler = light.location, light.rotation
        obj.visible_camera = False         # Cycles would show the area light's face
    add_camera(scene, *atrium.CAMERA, lens=18.0, sensor=36.0)
    return scene


def build_furnace(name, rho):
    """A closed furnace for the energy tests and ``bench/bench_furnace.py``: the atrium
    (``name='atrium'``) inside an enclosing box, or ``scenes.stacked_room``
    (``'stack'``, closed already), every material of albedo ``rho``, one point light
    (it only chooses the lit sides: the caller replaces the first radiance)."""
    if name == "atrium":
        scene = build_atrium()
        for ob in list(scene.objects):
            if ob.type == 'LIGHT':
                bpy.data.objects.remove(ob)
        X, Y, Z0, Z1 = 22.0, 16.0, -3.0, 27.0
        box = np.array([[-X, -Y, Z0], [X, Y, Z1]])
        lamp = (0.0, 0.0, 5.0)
        mat = diffuse_material("Enclosure", (rho, rho, rho))
        tris = _core_scenes().box(box[0], box[1], inward=True)
        mesh_object("Enclosure", tris, mat, scene.collection)
    elif name == "stack":
        scene = reset()
        sc = _core_scenes().stacked_room()
        mat = diffuse_material("Stacked", (rho, rho, rho))
        for g, part in enumerate(sc.names):
            mesh_object(part, sc.triangles[sc.groups == g], mat, scene.collection)
        lamp = (2.0, 1.0, 2.0)
    else:
        raise ValueError(f"no furnace scene {name!r}")
    for mat in bpy.data.materials:
        if mat.node_tree and "Principled BSDF" in mat.node_tree.nodes:
            mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = \
                (rho, rho, rho, 1.0)
    data = bpy.data.lights.new("Lamp", 'POINT')
    data.energy = 100.0
    obj = bpy.data.objects.new("Lamp", data)
    obj.location = lamp
    scene.collection.objects.link(obj)
    return scene


BUILDERS = {"cornell_box": build_cornell_box, "sun_room": build_sun_room,
            "light_types": build_light_types, "atrium": build_atrium}


def main(out_dir=HERE):
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, build in BUILDERS.items():
        build()
        path = out_dir / f"{name}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=False)
        written.append(path)
        print(f"build_samples: {path}")
    return written


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else HERE)
