"""File > Export > Shadow Maps glTF: the baked scene with its maps (``addon/gltf_export.py``)."""

import os

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..addon import gltf_export, results


class SHADOW_MAPS_OT_export_gltf(bpy.types.Operator, ExportHelper):
    """Export the scene as glTF 2.0 with its baked maps on a second UV set (TEXCOORD_1)"""

    bl_idname = "export_scene.shadow_maps_gltf"
    bl_label = "Export Shadow Maps glTF"
    bl_options = {'REGISTER', 'PRESET'}

    filename_ext = ".glb"
    filter_glob: StringProperty(default="*.glb;*.gltf", options={'HIDDEN'})
    form: EnumProperty(
        name="Form", description="How the maps are written into the materials",
        items=(('UNLIT', "Unlit", "KHR_materials_unlit with the map as base colour texture: "
                "any glTF viewer (three.js, Babylon.js, model-viewer) shows the bake as it "
                "is, with no lights; lighting maps are multiplied by the material's mean "
                "colour"),
               ('LIGHTMAP', "Lightmap", "The materials as they are (base colour, textures, "
                "normal maps) plus MOZ_lightmap (the map on TEXCOORD_1, intensity pi / "
                "2^exposure): three.js lightMap, Hubs, engines; needs lighting maps")),
        default='UNLIT')
    exposure: FloatProperty(
        name="Exposure", description="Stops the maps are scaled by before the 8-bit sRGB "
        "encoding (values above 1 after it clip); written in extras.shadow_maps.scale",
        default=0.0, min=-16.0, max=16.0, soft_min=-6.0, soft_max=6.0)
    hdr: BoolProperty(
        name="HDR Maps Beside", description="Also write the float maps as OpenEXR files "
        "beside the glTF file (named in extras.shadow_maps.hdr)", default=False)

    @classmethod
    def poll(cls, context):
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode to export")
            return False
        if not any(o.type == 'MESH' and results.has_bake(o) for o in context.scene.objects):
            cls.poll_message_set("Nothing is baked: bake shadow maps first")
            return False
        return True

    def execute(self, context):
        path = self.filepath
        if os.path.splitext(path)[1].lower() not in (".glb", ".gltf"):
            path = os.path.splitext(path)[0] + ".glb"
        try:
            report = gltf_export.export_gltf(context, path, form=self.form,
                                             exposure=self.exposure, hdr=self.hdr)
        except (gltf_export.ExportError, OSError, RuntimeError) as error:
            self.report({'ERROR'}, str(error).splitlines()[0] if str(error) else "failed")
            return {'CANCELLED'}
        for line in report["warnings"]:
            self.report({'WARNING'}, line)
        clipped = max(report["clipped"].values(), default=0.0)
        if clipped > 0.01:
            self.report({'WARNING'}, f"{100 * clipped:.1f} % of the texels clip at the "
                        f"exposure {self.exposure:g}: lower it or add HDR maps")
        self.report({'INFO'}, f"Wrote {path}: {report['objects']} baked object(s), "
                    f"{report['images']} map image(s), form {self.form.lower()}")
        return {'FINISHED'}


def menu_export(self, context):
    self.layout.operator(SHADOW_MAPS_OT_export_gltf.bl_idname,
                         text="Shadow Maps glTF (.glb, .gltf)")


classes = (SHADOW_MAPS_OT_export_gltf,)
menus = ((bpy.types.TOPBAR_MT_file_export, menu_export),)
