"""Blender side of Shadow Maps: settings, panels, preferences, CLI, bridge.

Each registering module exports ``classes`` (and optionally ``pointers``:
``(owner type, attribute, PropertyGroup)`` triples, or ``menus``: ``(menu,
draw)`` pairs); :func:`register_modules` registers them in one loop, for
``addon/`` and ``operators/`` alike.  The CLI command is registered apart.
"""

import bpy
from bpy.props import PointerProperty

from . import (cli, estimates, mesh_layout, panel_state, panels, preferences, properties,
               versioning)

_modules = (properties, preferences, mesh_layout, estimates, panel_state, panels)


def register_modules(modules):
    """Register every module's ``classes``, then its ``pointers`` and ``menus``."""
    for module in modules:
        for cls in module.classes:
            bpy.utils.register_class(cls)
        for owner, name, group in getattr(module, "pointers", ()):
            setattr(owner, name, PointerProperty(type=group))
        for menu, draw in getattr(module, "menus", ()):
            menu.append(draw)


def unregister_modules(modules):
    """Undo :func:`register_modules`, in reverse order."""
    for module in reversed(modules):
        for menu, draw in getattr(module, "menus", ()):
            menu.remove(draw)
        for owner, name, _group in reversed(getattr(module, "pointers", ())):
            delattr(owner, name)
        for cls in reversed(module.classes):
            bpy.utils.unregister_class(cls)


@bpy.app.handlers.persistent
def _forget_stale(*args):
    """Geometry or transform updates (and file loads) drop the panel's cached
    staleness of the maps (``mesh_layout.is_stale``)."""
    mesh_layout.forget_stale(None, args[1] if len(args) > 1 else None)


def register():
    register_modules(_modules)
    cli.register()
    bpy.app.handlers.depsgraph_update_post.append(_forget_stale)
    bpy.app.handlers.load_post.append(_forget_stale)
    for kind, handler in panel_state.handlers + versioning.handlers:
        getattr(bpy.app.handlers, kind).append(handler)


def unregister():
    for kind, handler in panel_state.handlers + versioning.handlers:
        if handler in getattr(bpy.app.handlers, kind):
            getattr(bpy.app.handlers, kind).remove(handler)
    panel_state.disarm()
    for handlers in (bpy.app.handlers.depsgraph_update_post, bpy.app.handlers.load_post):
        if _forget_stale in handlers:
            handlers.remove(_forget_stale)
    cli.unregister()
    unregister_modules(_modules)
