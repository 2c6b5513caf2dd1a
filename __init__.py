"""Shadow Maps: bake diffuse radiosity into image textures (Jacob 1993).

Blender imports this module when the extension is enabled. It imports nothing
from Blender at module level, so ``core`` can be used without Blender through
the same package.
"""


def register():
    from . import addon, operators
    addon.register()
    operators.register()


def unregister():
    from . import addon, operators
    operators.unregister()
    addon.unregister()


def __getattr__(name):
    """``glTF2ExportUserExtension`` / ``glTF2ImportUserExtension``: Blender's glTF
    exporter and importer look them up on every enabled add-on's module
    (``addon/gltf_hooks.py``); imported only when asked."""
    if name == "glTF2ExportUserExtension":
        from .addon.gltf_hooks import GltfHooks
        return GltfHooks
    if name == "glTF2ImportUserExtension":
        from .addon.gltf_hooks import GltfImportHooks
        return GltfImportHooks
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
