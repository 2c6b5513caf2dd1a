"""What the add-on keeps while Blender runs, on the window manager.

The panel's figures (:mod:`.panel_state`), the laid-out texel counts
(:mod:`.estimates`) and the cached staleness of the maps (:mod:`.mesh_layout`)
are property groups on ``window_manager`` (``shadow_maps_*`` pointers): they
live as long as Blender runs and are never saved, and no module keeps state in
a global.
"""

import bpy


def group(name, context=None):
    """The window manager's property group ``name``, or None (the add-on is not
    registered, or there is no window manager)."""
    wm = (context or bpy.context).window_manager
    return getattr(wm, name, None) if wm is not None else None


def collection(name, field):
    """The collection ``field`` of the window manager's group ``name``, or None
    (not registered)."""
    found = group(name)
    return getattr(found, field) if found is not None else None
