"""The Shadow Maps panel (Properties editor > Render, beside Bake)."""

import bpy

from . import estimates, scene_io

class RENDER_PT_shadow_maps(bpy.types.Panel):
    bl_label = "Shadow Maps"
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "render"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        settings = context.scene.shadow_maps
        layout.prop(settings, "objects")

        col = layout.column(heading="Faces")
        col.prop(settings, "cluster_angle")
        col.prop(settings, "cluster_epsilon")
        col.prop(settings, "keep_materials")
        col.prop(settings, "show_clusters")
        col.operator("shadow_maps.cluster", icon='MOD_EDGESPLIT')

        col = layout.column(heading="Maps")
        col.prop(settings, "texel_size")
        col.prop(settings, "max_resolution")
        col.prop(settings, "margin")
        col.prop(settings, "atlas_scope")
        col.prop(settings, "atlas_size")
        col.prop(settings, "map_mode")
        sub = col.column()
        sub.active = settings.map_mode == 'LIGHTING'
        sub.prop(settings, "live_specular")
        sub.prop(settings, "directional")
        obj = context.object
        if obj is not None and obj.type in scene_io.BAKEABLE:
            col.prop(obj.shadow_maps, "texel_size", text=f"{obj.name} Texel Size")
        col.operator("shadow_maps.views", icon='UV')

        objects = scene_io.target_objects(context, settings.objects, bakeable=True)
        depsgraph = context.evaluated_depsgraph_get()
        _, seconds, nbytes, text = estimates.summary(objects, settings, depsgraph=depsgraph,
                                                     cached=True)
        box = layout.box()
        box.label(text=f"{len(objects)} object(s): {text}",
                  icon='ERROR' if estimates.warning(seconds, nbytes) else 'INFO')
        stale = stale_objects(context, depsgraph)
        if stale:
            names = ", ".join(o.name for o in stale[:3]) + (", ..." if len(stale) > 3 else "")
            box.label(text=f"Maps out of date (mesh, modifiers or transform changed since "
                      f"the bake): {names}", icon='ERROR')

        col = layout.column(heading="Bake")
        col.prop(settings, "shadow_quality")
        col.prop(settings, "supersample")
        col.prop(settings, "edge_samples")
        col.prop(settings, "use_world")
        col.prop(settings, "bake_light_groups")
        if settings.light_groups:
            box = layout.box()
            box.use_property_split = False
            box.label(text="Light Groups (display, animatable)", icon='LIGHT')
            for item in settings.light_groups:
                row = box.row(align=True)
                row.label(text=item.name)
                row.prop(item, "color", text="")
                row.prop(item, "intensity")
        col = layout.column(heading="Indirect")
        col.prop(settings, "indirect", text="Bounce Light")
        sub = col.column()
        sub.active = settings.indirect
        sub.prop(settings, "indirect_threshold")
        sub.prop(settings, "indirect_bounces")
        sub.prop(settings, "form_factors")
        if settings.form_factors != 'ANALYTIC':
            sub.prop(settings, "hemicube_resolution")
        sub.prop(settings, "indirect_ambient")
        sub.prop(settings, "cancel_keeps")
        progress = context.window_manager.shadow_maps_progress
        if progress.running:
            eta = f", {progress.eta:.0f} s left" if progress.eta >= 0 else ""
            if progress.phase == 'INDIRECT':
                col.progress(factor=min(1.0, max(0.0, 1.0 - progress.unshot)),
                             text=f"Indirect: {100 * progress.unshot:.1f} % unshot{eta} "
                             "(Esc stops)")
            elif progress.phase == 'GATHER':
                col.progress(factor=progress.done / max(progress.total, 1),
                             text=f"Indirect: refining texels{eta} (Esc stops)")
            elif progress.phase == 'VISIBLE':
                col.progress(factor=progress.done / max(progress.total, 1),
                             text=f"Finding texels inside geometry{eta} (Esc cancels)")
            elif progress.phase == 'PREPARE':
                col.progress(factor=progress.done / max(progress.total, 1),
                             text=f"Indirect: preparing{eta} (Esc stops)")
            elif progress.phase == 'GROUPS':
                col.progress(factor=progress.done / max(progress.total, 1),
                             text=f"Light group {progress.done} of {progress.total}")
            elif progress.phase == 'LAYOUT':
                col.progress(factor=progress.done / max(progress.total, 1),
                             text="Preparing the maps (Esc cancels)")
            else:
                col.progress(factor=progress.done / max(progress.total, 1),
                             text=f"{progress.done:,} / {progress.total:,} texels{eta} "
                             "(Esc cancels)")
        else:
            col.operator("shadow_maps.bake", icon='RENDER_STILL')
            col.operator("shadow_maps.bake_farm", icon='NETWORK_DRIVE')
        if settings.last_bake_texels:
            col.label(text=f"Last bake: {settings.last_bake_texels:,} texels in "
                      f"{settings.last_bake_seconds:.1f} s", icon='TIME')
            r, w, o, lost = settings.last_bake_ledger
            if r + w + o > 0:
                col.label(text=f"Bounced light: {100 * r:.1f} % received, {100 * w:.1f} % "
                          f"to the world, {100 * lost:.2f} % lost", icon='LIGHT')
        row = col.row(align=True)
        row.operator("shadow_maps.baked_lighting", text="Baked", icon='SHADING_TEXTURE')
        row.operator("shadow_maps.live_lighting", text="Live", icon='LIGHT')
        col.operator("shadow_maps.clear", icon='TRASH')

        col = layout.column(heading="Files")
        row = col.row(align=True)
        row.operator("import_scene.htf", text="Import HTF/HPF", icon='IMPORT')
        row.operator("export_scene.htf", text="Export", icon='EXPORT')


def stale_objects(context, depsgraph):
    """The scene's baked mesh objects whose maps no longer fit their evaluated mesh."""
    from . import results
    return [o for o in context.scene.objects if o.type in scene_io.BAKEABLE and results.has_bake(o)
            and scene_io.is_stale(o, depsgraph, cached=True)]


classes = (RENDER_PT_shadow_maps,)
