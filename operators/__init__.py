"""One module per user action; each exports ``classes`` (and optionally ``menus``)."""

import bpy

from . import bake, bake_farm, clear, cluster, htf_io, live, views

_modules = (htf_io, cluster, views, bake, bake_farm, live, clear)


def register():
    for module in _modules:
        for cls in module.classes:
            bpy.utils.register_class(cls)
        for menu, draw in getattr(module, "menus", ()):
            menu.append(draw)


def unregister():
    for module in reversed(_modules):
        for menu, draw in getattr(module, "menus", ()):
            menu.remove(draw)
        for cls in reversed(module.classes):
            bpy.utils.unregister_class(cls)
