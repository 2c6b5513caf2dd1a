"""Create the per-face views, the atlas and the ``ShadowMap`` UV map (the report's ``htffac``)."""

import json

import bpy

from ..addon import mesh_layout, scene_io
from .cluster import cluster_objects, settings_usable


class SHADOW_MAPS_OT_views(bpy.types.Operator):
    """Create one projection per face, pack the maps into atlas images and write the ShadowMap UV map"""

    bl_idname = "shadow_maps.views"
    bl_label = "Create Views"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        problem = scene_io.targets_problem(context)
        if problem:
            cls.poll_message_set(problem)
            return False
        return True

    def execute(self, context):
        settings = context.scene.shadow_maps
        objects = scene_io.target_objects(context, settings.objects)
        if not settings_usable(self, settings, objects):
            return {'CANCELLED'}
        missing = [o for o in objects if scene_io.face_attribute(o.data) is None]
        if missing:  # views need faces: cluster those without, with the scene settings
            cluster_objects(missing, settings)
        try:
            result, inputs = mesh_layout.build_layout(objects, settings)
        except ValueError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        for k, obj in enumerate(objects):
            start, stop = inputs["loop_ranges"][k]
            scene_io.write_uv_map(obj.data, result.loop_uv[start:stop])
            record = mesh_layout.layout_record(result, inputs, k, settings)
            obj.data[mesh_layout.LAYOUT_KEY] = json.dumps(record)
            obj.data.update()
        sizes = ", ".join(f"{w}×{h}" for w, h in result.atlas.page_sizes.tolist())
        capped = int(result.views.capped.sum())
        self.report({'INFO'}, f"{result.n_texels} texels in {result.atlas.n_pages} atlas "
                    f"page(s) ({sizes}), {100 * result.atlas.utilization:.0f}% used"
                    + (f"; {capped} face(s) got coarser texels (max map size)" if capped else ""))
        return {'FINISHED'}


classes = (SHADOW_MAPS_OT_views,)
