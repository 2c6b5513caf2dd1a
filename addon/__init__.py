"""Blender side of Shadow Maps: settings, panels, preferences, CLI, bridge.

Each registering module exports ``classes`` (and optionally ``pointers``:
``(owner type, attribute, PropertyGroup)`` triples, or ``menus``: ``(menu,
draw)`` pairs); :func:`register_modules` registers them in one loop, for
``addon/`` and ``operators/`` alike.  The CLI command is registered apart.
"""

import bpy
from bpy.props import PointerProperty

from . import cli, panels, preferences, properties

_modules = (properties, preferences, panels)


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


def register():
    register_modules(_modules)
    cli.register()


def unregister():
    cli.unregister()
    unregister_modules(_modules)
