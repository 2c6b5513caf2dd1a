"""Add-on preferences (machine-wide, not stored in .blend files)."""

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty, StringProperty


class ShadowMapsPreferences(bpy.types.AddonPreferences):
    # The extension's package: 'shadow_maps' or 'bl_ext.<repository>.shadow_maps'.
    bl_idname = __package__.rpartition(".")[0]

    workers: IntProperty(
        name="Worker Processes", description="Processes a bake may use; 0 uses one per CPU core",
        default=0, min=0, max=256)
    farm_scheduler: StringProperty(
        name="Farm Scheduler", default="tcp://127.0.0.1:8786",
        description="Address of the Dask scheduler Bake on Farm sends tasks to "
                    "(tcp://host:port, or tls:// for a farm outside this machine; see docs/farm.md)")
    farm_cache_dir: StringProperty(
        name="Farm Cache", subtype='DIR_PATH', default="",
        description="Folder of the farm's task-result cache; empty: the user cache folder "
                    "(or $SHADOW_MAPS_CACHE)")
    farm_use_cache: BoolProperty(
        name="Use Cache", default=True,
        description="Serve tasks already computed from the farm cache")
    farm_timeout: FloatProperty(
        name="Connect Timeout", default=5.0, min=0.5, max=120.0, unit='TIME_ABSOLUTE',
        description="Seconds to reach the scheduler and a first worker before the bake fails")

    def draw(self, context):
        self.layout.prop(self, "workers")
        col = self.layout.column(heading="Farm")
        col.prop(self, "farm_scheduler")
        col.prop(self, "farm_cache_dir")
        col.prop(self, "farm_use_cache")
        col.prop(self, "farm_timeout")


classes = (ShadowMapsPreferences,)
