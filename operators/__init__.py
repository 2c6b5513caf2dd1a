"""One module per user action; each exports ``classes`` (and optionally ``menus``)."""

from ..addon import register_modules, unregister_modules
from . import bake, bake_farm, clear, cluster, export_gltf, htf_io, live, views

_modules = (htf_io, cluster, views, bake, bake_farm, live, clear, export_gltf)


def register():
    register_modules(_modules)


def unregister():
    unregister_modules(_modules)
