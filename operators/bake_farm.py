"""Bake on a Dask farm: the Bake operator with the farm as executor (docs/farm.md)."""

import bpy
from bpy.props import StringProperty

from ..addon import bake_session, farm, scene_io
from . import bake


_BAKE = bake.SHADOW_MAPS_OT_bake


class SHADOW_MAPS_OT_bake_farm(bpy.types.Operator):
    """Bake the shadow maps on the Dask farm of the add-on preferences (tasks already
    computed come from the farm cache)"""

    bl_idname = "shadow_maps.bake_farm"
    bl_label = "Bake on Farm"
    bl_options = {'REGISTER', 'UNDO'}

    scheduler: StringProperty(
        name="Scheduler", default="", options={'SKIP_SAVE'},
        description="Scheduler address (tcp://host:port); empty: the add-on preferences")
    confirmed: bake.CONFIRMED
    pack: bake.PACK

    def _start(self, context, timeout=None):
        objects = scene_io.target_objects(context, context.scene.shadow_maps.objects, bakeable=True)
        self.session = bake_session.BakeSession(
            context, objects, farm=farm.settings(context, self.scheduler), pack=self.pack)
        self.status = farm.StatusLine(self.session.farm)
        self.iterator = self.session.steps(timeout=timeout)

    def execute(self, context):
        try:
            return _BAKE.execute(self, context)
        except farm.FarmError as error:       # lost connection, worker error: scene unchanged
            self.report({'ERROR'}, f"Farm bake failed: {error}")
            return {'CANCELLED'}

    def modal(self, context, event):
        result = _BAKE.modal(self, context, event)
        if (event.type == 'TIMER' and 'RUNNING_MODAL' in result
                and context.workspace is not None):
            progress = context.window_manager.shadow_maps_progress
            context.workspace.status_text_set(
                f"Shadow Maps: {progress.done:,} / {progress.total:,} texels, "
                f"{self.status.text()} (Esc cancels)")
        return result


# The Bake operator's other methods (poll, invoke, helpers): a registered operator
# class cannot be subclassed, so they are borrowed.
for _name, _value in _BAKE.__dict__.items():
    if (not _name.startswith(("__", "bl_")) and _name not in SHADOW_MAPS_OT_bake_farm.__dict__
            and (callable(_value) or isinstance(_value, (classmethod, staticmethod)))):
        setattr(SHADOW_MAPS_OT_bake_farm, _name, _value)

classes = (SHADOW_MAPS_OT_bake_farm,)
