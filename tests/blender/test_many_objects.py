"""Writing the maps of many objects stays linear and reports progress (issue 32,
finding 12).

The writing phase was quadratic: every material's nodes were built by Python edits,
and Blender updates a node tree after each edit at a cost that grows with the
materials in the file; every page's scratch scene and image were made and removed,
and a removal walks the whole file. What is counted here is the work that grew, not
the time: the lookups built per write (:data:`map_sampler.built`) and the scratch
scenes made per write do not grow with the number of objects, and the materials
copied from one template are the ones a fresh build makes.
"""
import bpy

from shadow_maps.addon import bake_session, directional, map_images, map_sampler, results
from shadow_maps.addon import scene_io


def cubes(n, sizes=(1.0,), material=None):
    """``n`` cubes in a row (sizes cycling through ``sizes``: maps of different page
    sizes), one point lamp, direct light, 0.5 m texels."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    for k in range(n):
        bpy.ops.mesh.primitive_cube_add(size=sizes[k % len(sizes)],
                                        location=(4.0 * k, 0.0, 0.0))
        if material is not None:
            bpy.context.object.data.materials.append(material())
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
    lamp.location = (2.0, -3.0, 4.0)
    lamp.data.energy = 500.0
    bpy.context.scene.collection.objects.link(lamp)
    settings = bpy.context.scene.shadow_maps
    settings.objects, settings.texel_size, settings.indirect = 'ALL', 0.5, False
    return settings


def principled():
    """One user material (a Principled BSDF) shared by every cube."""
    material = bpy.data.materials.get("Paint")
    if material is None:
        material = bpy.data.materials.new("Paint")
        material.use_nodes = True
    return material


def bake(lines=None, pack=True):
    """Bake every cube; returns (objects, lookups built while writing, scratch scenes
    made while writing)."""
    objects = scene_io.target_objects(bpy.context, 'ALL', bakeable=True)
    session = bake_session.BakeSession(bpy.context, objects, pack=pack)
    for _ in session.steps():
        pass
    if lines is not None:
        session.on_line, session.line_seconds = lines.append, 0.0
    built, scenes = map_sampler.built, map_images.scratch_scenes
    session.finish()
    return objects, map_sampler.built - built, map_images.scratch_scenes - scenes


def signature(tree):
    """The nodes (kind, image, unlinked input values) and links of a tree, by name."""
    def value(socket):
        v = getattr(socket, "default_value", None)
        if v is None or socket.is_linked:
            return None
        if hasattr(v, "__len__"):
            return tuple(round(float(x), 6) for x in v)
        return round(float(v), 6) if isinstance(v, (int, float)) else str(v)
    nodes = sorted((n.name, n.bl_idname, getattr(getattr(n, "image", None), "name", None),
                    tuple(value(s) for s in n.inputs)) for n in tree.nodes)
    links = sorted((l.from_node.name, l.from_socket.identifier, l.to_node.name,
                    l.to_socket.identifier) for l in tree.links)
    return nodes, links


def test_the_writing_builds_one_lookup_whatever_the_number_of_objects():
    """Radiance maps: 3 and 9 objects build the same number of lookups (one, for the
    template) and one scratch scene; no template is left; every object's hook
    material is the one a fresh build makes for its own image (its page size too)."""
    counts = {}
    for n in (3, 9):
        cubes(n, sizes=(1.0, 2.0, 3.0))
        objects, built, scenes = bake()
        counts[n] = (built, scenes)
        assert not [m for m in bpy.data.materials if m.name.startswith(results.TEMPLATE_NAME)]
        sizes = set()
        for obj in objects:
            image = results.baked_image(obj)
            sizes.add(tuple(image.size))
            fresh = results._new_hook(image)
            assert signature(obj.material_slots[0].material.node_tree) == \
                signature(fresh.node_tree), obj.name
            bpy.data.materials.remove(fresh)
        assert len(sizes) == 3                     # three page sizes, one template
    assert counts[3] == counts[9] == (1, 1), counts


def test_lighting_maps_with_directions_copy_one_template_per_user_material():
    """Lighting maps (a shared Principled material, direction maps): 2 and 6 objects
    build the same lookups (the lighting and the direction map of one template);
    every display material looks up its own object's map and direction map, as a
    fresh conversion of the user's material does."""
    counts = {}
    for n in (2, 6):
        settings = cubes(n, sizes=(1.0, 2.0), material=principled)
        settings.map_mode, settings.directional = 'LIGHTING', True
        objects, built, scenes = bake()
        counts[n] = built
        for obj in objects:
            image = results.baked_image(obj)
            shown = obj.material_slots[0].material
            assert shown.get(results.DISPLAY_KIND_KEY) == 'COPY'
            images = {n.image.name for n in shown.node_tree.nodes if n.type == 'TEX_IMAGE'}
            assert images == {image.name, directional.direction_image(image).name}
            fresh = results._converted(principled(), image, False)
            assert signature(shown.node_tree) == signature(fresh.node_tree), obj.name
            bpy.data.materials.remove(fresh)
    assert counts[2] == counts[6] == 2, counts


def test_progress_lines_come_while_the_maps_are_written(tmp_path):
    """Beside a saved .blend: lines while the images are made, while their files are
    written and while the objects are hooked up (every step here: line_seconds 0)."""
    cubes(5)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "five.blend"))
    lines = []
    objects, _, _ = bake(lines, pack=False)
    assert lines[0] == "writing the maps of 5 object(s)"
    for what in ("images made", "files written", "objects hooked up"):
        assert len([l for l in lines if l.endswith(what)]) == 5, (what, lines)
    assert "writing the maps: 5 of 5 files written" in lines
    order = [next(i for i, l in enumerate(lines) if l.endswith(what))
             for what in ("images made", "files written", "objects hooked up")]
    assert order == sorted(order), lines
