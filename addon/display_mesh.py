"""Maps on objects whose modifiers change the topology (Subdivision, Array, Mirror...).

Their maps' ``ShadowMap`` UVs belong to the corners of the *evaluated* mesh, which
the original mesh does not have. They are kept on a **display helper**: a mesh
object (``"ShadowMaps <object>"``) holding a copy of the evaluated mesh's
polygons as baked, with the ``ShadowMap`` UV map, the ``shadow_map_face``
attribute and the layout record. It is linked to no collection (never rendered,
never in the bake's scene), hidden, and kept alive by the object's custom
property :data:`DISPLAY_KEY` and by the modifier below.

While the maps are shown, one Geometry Nodes modifier (:data:`MODIFIER`, node
group :data:`GROUP`) at the end of the object's stack copies the helper's UVs onto
the evaluated mesh, corner by corner (Object Info → Sample Index on Face Corner →
Store Named Attribute, 2D vector: a UV map to Eevee and Cycles). The user's
modifiers and mesh are never edited; *Live* removes the modifier, *Baked* puts it
back at the end, *Clear* removes modifier and helper. Cost and limits: docs/bake.md
(Maps in Blender, Modifiers).
"""

import bpy
import numpy as np

#: on the object: its display helper object
DISPLAY_KEY = "shadow_maps_display"
#: on the helper object: the object it belongs to (its name when made)
HELPER_KEY = "shadow_maps_helper"
#: on the node group: marks it as Shadow Maps'
GROUP_KEY = "shadow_maps_uv"
GROUP = "ShadowMaps UV"
MODIFIER = "ShadowMaps UV"
HELPER_PREFIX = "ShadowMaps "
#: the group's object input
SOCKET = "Display"


def alive(block):
    """True for an ID that still exists (None or a removed one: False)."""
    if block is None:
        return False
    try:
        block.name
    except ReferenceError:
        return False
    return True


def node_group():
    """The Geometry Nodes group that copies a helper's UVs (made once per file)."""
    for group in bpy.data.node_groups:
        if group.get(GROUP_KEY) and group.bl_idname == 'GeometryNodeTree':
            return group
    group = bpy.data.node_groups.new(GROUP, 'GeometryNodeTree')
    group[GROUP_KEY] = 1
    group.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    group.interface.new_socket(SOCKET, in_out='INPUT', socket_type='NodeSocketObject')
    group.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    nodes, link = group.nodes, group.links.new
    g_in, g_out = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    info = nodes.new("GeometryNodeObjectInfo")
    read = nodes.new("GeometryNodeInputNamedAttribute")
    read.data_type = 'FLOAT_VECTOR'
    read.inputs["Name"].default_value = "ShadowMap"
    sample = nodes.new("GeometryNodeSampleIndex")
    sample.data_type, sample.domain = 'FLOAT_VECTOR', 'CORNER'
    index = nodes.new("GeometryNodeInputIndex")
    store = nodes.new("GeometryNodeStoreNamedAttribute")
    store.data_type, store.domain = 'FLOAT2', 'CORNER'
    store.inputs["Name"].default_value = "ShadowMap"
    for k, node in enumerate((g_in, info, read, index, sample, store, g_out)):
        node.location = (200 * k - 600, 0)
    link(g_in.outputs[SOCKET], info.inputs["Object"])
    link(info.outputs["Geometry"], sample.inputs["Geometry"])
    link(read.outputs["Attribute"], sample.inputs["Value"])
    link(index.outputs["Index"], sample.inputs["Index"])
    link(g_in.outputs["Geometry"], store.inputs["Geometry"])
    link(sample.outputs["Value"], store.inputs["Value"])
    link(store.outputs["Geometry"], g_out.inputs["Geometry"])
    return group


def _socket_id(group):
    return group.interface.items_tree[SOCKET].identifier


def helper_of(obj):
    """The object's display helper, or None."""
    helper = obj.get(DISPLAY_KEY)
    return helper if alive(helper) and isinstance(helper, bpy.types.Object) else None


def modifiers_of(obj):
    """Shadow Maps' UV modifiers on ``obj`` (found by their node group, whatever their name)."""
    return [m for m in obj.modifiers
            if m.type == 'NODES' and m.node_group is not None and m.node_group.get(GROUP_KEY)]


def make_helper(obj, co, corner_vert, loop_start):
    """A new helper object for ``obj``: a mesh of the evaluated polygons as baked.

    co : (P*3,) float32 local vertex coordinates; corner_vert : (L,) int32;
    loop_start : (M,) int32 (the evaluated mesh's own arrays, corner order kept).
    Not linked to any collection; ``obj[DISPLAY_KEY]`` is not set here."""
    mesh = bpy.data.meshes.new(HELPER_PREFIX + obj.name)
    mesh.vertices.add(len(co) // 3)
    mesh.vertices.foreach_set("co", np.asarray(co, np.float32))
    mesh.loops.add(len(corner_vert))
    mesh.loops.foreach_set("vertex_index", np.asarray(corner_vert, np.int32))
    mesh.polygons.add(len(loop_start))
    mesh.polygons.foreach_set("loop_start", np.asarray(loop_start, np.int32))
    mesh.update(calc_edges=True)
    helper = bpy.data.objects.new(HELPER_PREFIX + obj.name, mesh)
    helper.hide_render = helper.hide_viewport = helper.hide_select = True
    helper[HELPER_KEY] = obj.name
    return helper


def attach(obj):
    """Show the helper's UVs on ``obj``: the modifier, last in the stack. False when
    ``obj`` has no helper."""
    helper = helper_of(obj)
    if helper is None:
        return False
    group = node_group()
    active = obj.modifiers.active             # new() makes the new one active
    found = modifiers_of(obj)
    for extra in found[1:]:
        obj.modifiers.remove(extra)
    modifier = found[0] if found else obj.modifiers.new(MODIFIER, 'NODES')
    if modifier.node_group != group:
        modifier.node_group = group
    modifier[_socket_id(group)] = helper
    modifier.show_in_editmode = False
    modifier.show_expanded = False
    last = len(obj.modifiers) - 1
    index = list(obj.modifiers).index(modifier)
    if index != last:
        obj.modifiers.move(index, last)
    if active is not None and active != modifier:
        obj.modifiers.active = active
    obj.update_tag()
    return True


def detach(obj):
    """Remove the UV modifier(s) (the helper stays). Returns True if one was there."""
    found = modifiers_of(obj)
    for modifier in found:
        obj.modifiers.remove(modifier)
    if found:
        obj.update_tag()
    return bool(found)


def remove_helper(helper):
    """Delete a helper object and its mesh (nothing else uses them)."""
    if not alive(helper):
        return
    mesh = helper.data
    bpy.data.objects.remove(helper)
    if alive(mesh) and mesh.users == 0:
        bpy.data.meshes.remove(mesh)


def drop_group_if_unused():
    for group in list(bpy.data.node_groups):
        if group.get(GROUP_KEY) and group.users == 0:
            bpy.data.node_groups.remove(group)


def remove(obj):
    """Detach and delete ``obj``'s helper. Returns True if anything was there."""
    changed = detach(obj)
    helper = helper_of(obj)
    if DISPLAY_KEY in obj.keys():
        del obj[DISPLAY_KEY]
        changed = True
    if helper is not None:
        remove_helper(helper)
    drop_group_if_unused()
    return changed
