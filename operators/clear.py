"""Remove everything Shadow Maps added to the objects."""

import bpy

from ..addon import bake_scene, results, scene_io


def _targets(context, scope):
    """The mesh, curve and text objects, and the empties whose instances were baked."""
    return scene_io.target_objects(context, scope, bakeable=True) + [
        o for o in scene_io.scope_candidates(context, scope)
        if o.type == 'EMPTY' and results.has_shadow_maps_data(o)]


class SHADOW_MAPS_OT_clear(bpy.types.Operator):
    """Remove the bake, hook materials, images, ShadowMap UVs, faces and layout (files stay on disk)"""

    bl_idname = "shadow_maps.clear"
    bl_label = "Clear Shadow Maps"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        problem = scene_io.targets_problem(context, bakeable=True)
        if problem:
            cls.poll_message_set(problem)
            return False
        scope = context.scene.shadow_maps.objects
        objects = _targets(context, scope)
        if not any(results.has_shadow_maps_data(o) for o in objects):
            cls.poll_message_set("Nothing to clear: no Shadow Maps data on "
                                 + ("the selected objects" if scope == 'SELECTED'
                                    else "the scene's objects"))
            return False
        return True

    def execute(self, context):
        objects = _targets(context, context.scene.shadow_maps.objects)
        empties = [o for o in objects if o.type == 'EMPTY']
        # the objects of the collections whose instances were baked: their hook-up
        known = {o.name for o in objects}
        objects += [o for o in bake_scene.instanced_prototypes(empties) if o.name not in known]
        count = sum(results.clear_instancer(o) if o.type == 'EMPTY' else results.clear(o)
                    for o in objects)
        self.report({'INFO'}, f"Cleared {count} object(s)")
        return {'FINISHED'}


classes = (SHADOW_MAPS_OT_clear,)
