"""The Shadow Maps panel (Properties editor > Render) and its sub-panels.

The main panel holds the everyday settings (objects, texel size, maps), the
estimate, the Bake button or the bake's progress, the state of the maps (out of
date, the last bake's result) and Baked / Live / Clear; the sub-panels (Faces,
Maps, Light, Indirect, Farm, Files) hold the rest, collapsed until opened, as
Blender's own Bake panel does. The estimate and the out-of-date objects are read
from ``window_manager.shadow_maps_panel`` (addon/panel_state.py), never computed
while drawing.
"""

import bpy

from . import panel_state, scene_io

_PACKAGE = __package__.rpartition(".")[0]
_MODES = {'RADIANCE': "Radiance", 'LIGHTING': "Lighting"}


class _Base:
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "render"


def _split(layout):
    """``layout`` with labels on the left, as Blender's property panels."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


class RENDER_PT_shadow_maps(_Base, bpy.types.Panel):
    bl_label = "Shadow Maps"

    def draw(self, context):
        layout = _split(self.layout)
        settings = context.scene.shadow_maps
        col = layout.column()
        col.prop(settings, "objects")
        col.prop(settings, "texel_size")
        col.prop(settings, "map_mode")
        st = panel_state.state(context)
        if settings.map_mode == 'AUTO' and st is not None and st.current(context.scene) \
                and st.auto_mode:
            col.label(text=f"Automatic: {_MODES[st.auto_mode]} maps for these objects",
                      icon='MATERIAL')
        col.prop(settings, "indirect", text="Bounce Light")
        col.prop(settings, "use_world")
        _draw_estimate(layout, context, st)
        _draw_bake(layout, context)
        _draw_state(layout, context, st)


def _draw_estimate(layout, context, st):
    box = layout.box()
    if st is None or not st.current(context.scene):
        box.label(text="Estimating...", icon='TIME')
        panel_state.arm()
        return
    box.label(text=f"{st.n_objects} object(s): {st.text}",
              icon='ERROR' if st.warning else 'INFO')
    if st.counting:
        box.label(text="Counting the texels object by object...")
        panel_state.arm()
    elif not st.exact:
        box.label(text="Big objects estimated from their area (Bake counts them exactly)")
    if st.warning:
        box.label(text=f"The bake {st.warning}")


def _draw_bake(layout, context):
    progress = context.window_manager.shadow_maps_progress
    col = layout.column()
    if progress.running:
        col.progress(factor=_progress_factor(progress), text=progress_text(progress))
        return
    col.scale_y = 1.4
    col.operator("shadow_maps.bake", icon='RENDER_STILL')


def _progress_factor(progress):
    if progress.phase == 'INDIRECT':
        return min(1.0, max(0.0, 1.0 - progress.unshot))
    return progress.done / max(progress.total, 1)


def progress_text(progress):
    """The progress bar's line for the bake's phase."""
    eta = f", {progress.eta:.0f} s left" if progress.eta >= 0 else ""
    phase = progress.phase
    if phase == 'INDIRECT':
        return f"Indirect: {100 * progress.unshot:.1f} % unshot{eta} (Esc stops)"
    if phase == 'GATHER':
        return f"Indirect: refining texels{eta} (Esc stops)"
    if phase == 'VISIBLE':
        return f"Finding texels inside geometry{eta} (Esc cancels)"
    if phase == 'PREPARE':
        return f"Indirect: preparing{eta} (Esc stops)"
    if phase == 'LAYOUT':
        return "Preparing the maps (Esc cancels)"
    if phase == 'GROUPS':
        return f"Light group {progress.done} of {progress.total} (Esc keeps the full bake)"
    return f"{progress.done:,} / {progress.total:,} texels{eta} (Esc cancels)"


def _draw_state(layout, context, st):
    settings = context.scene.shadow_maps
    col = layout.column(align=True)
    if st is not None and st.current(context.scene) and st.n_stale:
        col.label(text=f"Maps out of date ({st.n_stale} object(s): {st.stale}): the mesh, "
                  "modifiers or transform changed since the bake; bake again", icon='ERROR')
    if settings.last_bake_texels:
        mode = _MODES.get(settings.last_bake_map_mode, "")
        col.label(text=f"Last bake: {mode + ' maps, ' if mode else ''}"
                  f"{settings.last_bake_texels:,} texels in {settings.last_bake_seconds:.1f} s",
                  icon='CHECKMARK')
        r, w, o, lost = settings.last_bake_ledger
        if r + w + o > 0:
            col.label(text=f"Bounced light: {100 * r:.1f} % received, {100 * w:.1f} % "
                      f"to the world, {100 * lost:.2f} % lost", icon='LIGHT')
    row = layout.row(align=True)
    row.operator("shadow_maps.baked_lighting", text="Baked", icon='SHADING_TEXTURE')
    row.operator("shadow_maps.live_lighting", text="Live", icon='LIGHT')
    row.operator("shadow_maps.clear", text="Clear", icon='TRASH')


class _Sub(_Base):
    bl_parent_id = "RENDER_PT_shadow_maps"
    bl_options = {'DEFAULT_CLOSED'}


class RENDER_PT_shadow_maps_faces(_Sub, bpy.types.Panel):
    bl_label = "Faces"

    def draw(self, context):
        layout = _split(self.layout)
        settings = context.scene.shadow_maps
        col = layout.column()
        col.prop(settings, "cluster_angle")
        col.prop(settings, "chart_angle")
        col.prop(settings, "cluster_epsilon")
        col.prop(settings, "keep_materials")
        col.prop(settings, "show_clusters")
        col.operator("shadow_maps.cluster", icon='MOD_EDGESPLIT')


class RENDER_PT_shadow_maps_maps(_Sub, bpy.types.Panel):
    bl_label = "Maps"

    def draw(self, context):
        layout = _split(self.layout)
        settings = context.scene.shadow_maps
        obj = context.object
        col = layout.column()
        if obj is not None and obj.type in scene_io.BAKEABLE:
            col.prop(obj.shadow_maps, "texel_size", text=f"{obj.name} Texel Size")
        col.prop(settings, "max_resolution")
        col.prop(settings, "margin")
        col.prop(settings, "atlas_scope")
        col.prop(settings, "atlas_size")
        sub = col.column(heading="Lighting Maps")
        sub.active = settings.map_mode != 'RADIANCE'
        sub.prop(settings, "live_specular")
        sub.prop(settings, "directional")
        col.operator("shadow_maps.views", icon='UV')


class RENDER_PT_shadow_maps_light(_Sub, bpy.types.Panel):
    bl_label = "Light"

    def draw(self, context):
        layout = _split(self.layout)
        settings = context.scene.shadow_maps
        col = layout.column()
        col.prop(settings, "shadow_quality")
        col.prop(settings, "supersample")
        col.prop(settings, "edge_samples")
        col.prop(settings, "bake_light_groups")
        if settings.light_groups:
            box = self.layout.box()
            box.label(text="Light Groups (display, animatable)", icon='LIGHT')
            for item in settings.light_groups:
                row = box.row(align=True)
                row.label(text=item.name)
                row.prop(item, "color", text="")
                row.prop(item, "intensity")


class RENDER_PT_shadow_maps_indirect(_Sub, bpy.types.Panel):
    bl_label = "Indirect"

    def draw_header(self, context):
        self.layout.prop(context.scene.shadow_maps, "indirect", text="")

    def draw(self, context):
        layout = _split(self.layout)
        settings = context.scene.shadow_maps
        col = layout.column()
        col.active = settings.indirect
        col.prop(settings, "indirect_threshold")
        col.prop(settings, "indirect_bounces")
        col.prop(settings, "form_factors")
        if settings.form_factors != 'ANALYTIC':
            col.prop(settings, "hemicube_resolution")
        col.prop(settings, "indirect_ambient")
        col.prop(settings, "cancel_keeps")


class RENDER_PT_shadow_maps_farm(_Sub, bpy.types.Panel):
    bl_label = "Farm"

    def draw(self, context):
        layout = _split(self.layout)
        addon = context.preferences.addons.get(_PACKAGE)
        col = layout.column()
        if addon is not None and hasattr(addon.preferences, "farm_scheduler"):
            col.prop(addon.preferences, "farm_scheduler")
        if not context.window_manager.shadow_maps_progress.running:
            col.operator("shadow_maps.bake_farm", icon='NETWORK_DRIVE')


class RENDER_PT_shadow_maps_files(_Sub, bpy.types.Panel):
    bl_label = "Files"

    def draw(self, context):
        layout = _split(self.layout)
        row = layout.row(align=True)
        row.operator("import_scene.htf", text="Import HTF/HPF", icon='IMPORT')
        row.operator("export_scene.htf", text="Export", icon='EXPORT')


classes = (RENDER_PT_shadow_maps, RENDER_PT_shadow_maps_faces, RENDER_PT_shadow_maps_maps,
           RENDER_PT_shadow_maps_light, RENDER_PT_shadow_maps_indirect,
           RENDER_PT_shadow_maps_farm, RENDER_PT_shadow_maps_files)
