"""Switch the scene between live lighting and the baked shadow maps."""

import bpy

from ..addon import bake_scene, results, scene_io


def _scene_objects(context):
    """The scene's mesh, curve and text objects, and the objects of the collections
    whose instances its empties had baked (they need not be in the scene)."""
    own = [o for o in context.scene.objects if o.type in scene_io.BAKEABLE]
    known = {o.name for o in own}
    return own + [o for o in bake_scene.instanced_prototypes(context.scene.objects)
                  if o.name not in known]


class SHADOW_MAPS_OT_live_lighting(bpy.types.Operator):
    """Show live lighting: put the objects' own materials back (the bakes are kept)"""

    bl_idname = "shadow_maps.live_lighting"
    bl_label = "Live Lighting"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if context.scene is None or not any(results.is_baked(o) for o in _scene_objects(context)):
            cls.poll_message_set("Nothing is baked" if not any(
                results.has_bake(o) for o in _scene_objects(context))
                else "Live lighting is already shown")
            return False
        return True

    def execute(self, context):
        count = sum(results.restore(o) for o in _scene_objects(context) if results.is_baked(o))
        self.report({'INFO'}, f"Live lighting on {count} object(s)")
        return {'FINISHED'}


class SHADOW_MAPS_OT_baked_lighting(bpy.types.Operator):
    """Show the baked shadow maps again on every baked object of the scene"""

    bl_idname = "shadow_maps.baked_lighting"
    bl_label = "Baked Lighting"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        objects = _scene_objects(context) if context.scene is not None else []
        if not any(results.has_bake(o) for o in objects):
            cls.poll_message_set("Nothing is baked")
            return False
        if all(results.is_baked(o) for o in objects if results.has_bake(o)):
            cls.poll_message_set("Baked lighting is already shown")
            return False
        return True

    def execute(self, context):
        objects = [o for o in _scene_objects(context)
                   if results.has_bake(o) and not results.is_baked(o)]
        settings = getattr(context.scene, "shadow_maps", None)
        specular = bool(settings.live_specular) if settings is not None else None
        warnings = []
        # lighting maps: the display follows the panel's Live Specular as it is now
        count = sum(results.reapply(o, specular=specular, warnings=warnings) for o in objects)
        for line in dict.fromkeys(warnings):
            self.report({'WARNING'}, line)
        self.report({'INFO'}, f"Baked lighting on {count} object(s)")
        return {'FINISHED'}


classes = (SHADOW_MAPS_OT_live_lighting, SHADOW_MAPS_OT_baked_lighting)
