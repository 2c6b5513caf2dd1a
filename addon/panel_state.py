"""The panel's cached figures: the estimate and the out-of-date maps.

Reading every polygon of every target object on each redraw made the UI slow on
big scenes. Instead a ``depsgraph_update_post`` handler counts the updates
(objects, modifiers, selection, settings) in ``window_manager.shadow_maps_panel``
and arms a timer; the timer waits until the updates have paused for
:data:`SETTLE` seconds, then computes the figures once and stores them there.
The panel only reads them. The texel count is first the fast one (area over
texel size squared, or an object's layout already counted); the timer then lays
out the objects not counted yet, one per tick, until the figure is the bake's
exact count (``exact``). Nothing is kept in module globals.
"""

import time

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty, StringProperty

from . import baked_state, estimates, map_mode, mesh_layout, scene_io, wm_state

#: Seconds without a new update before the figures are computed again.
SETTLE = 0.25
#: Objects of more polygons are not laid out by the panel (a 100k-triangle plane
#: takes about 5 s, too long a pause for the UI): their texels stay estimated from
#: their area until the Bake button or the command line counts them.
COUNT_POLYGONS = 20000
#: The scene settings the figures depend on: a change of one is seen at the next
#: redraw even where Blender sends no depsgraph update (a script setting a value).
KEYED = ("objects", "texel_size", "map_mode", "supersample", "shadow_quality", "indirect",
         "use_world", "max_resolution", "cluster_angle", "cluster_epsilon", "chart_angle",
         "keep_materials")


def settings_key(settings):
    """A short text of the :data:`KEYED` settings' values (cheap: a dozen reads)."""
    return repr(tuple(getattr(settings, name) for name in KEYED))


class ShadowMapsPanelState(bpy.types.PropertyGroup):
    """What the panel shows, computed by :func:`refresh` (window manager: not saved)."""

    updates: IntProperty(name="Updates", description="Depsgraph updates seen", default=0)
    computed_at: IntProperty(name="Computed At", description="``updates`` when the figures "
                             "were computed", default=-1)
    armed_at: IntProperty(default=-1)
    key: StringProperty(description="settings_key() when the figures were computed")
    scene: StringProperty(name="Scene", description="The scene the figures are of")
    n_objects: IntProperty(default=0)
    texels: FloatProperty(default=0.0)
    text: StringProperty(name="Estimate", description="One line: texels, time, memory")
    warning: StringProperty(name="Warning", description="Why the bake deserves a question")
    stale: StringProperty(name="Out of Date", description="Objects whose maps no longer "
                          "fit (comma-separated, at most three named)")
    n_stale: IntProperty(default=0)
    refresh_ms: FloatProperty(name="Refresh Time", description="Milliseconds the last "
                              "refresh took", default=0.0)
    exact: BoolProperty(name="Exact", description="Every object's texels counted by "
                        "its layout (else some by area)", default=False)
    counting: BoolProperty(name="Counting", description="Objects are left that the "
                           "panel lays out to count their texels", default=False)
    auto_mode: StringProperty(name="Automatic Maps", description="What Automatic maps "
                              "would make for these objects: 'RADIANCE' or 'LIGHTING'")

    def current(self, scene):
        """True when the figures are of ``scene`` as it is now."""
        return (self.computed_at == self.updates and self.scene == scene.name
                and self.key == settings_key(scene.shadow_maps))


def state(context=None):
    """The panel's figures (``window_manager.shadow_maps_panel``), or None."""
    return wm_state.group("shadow_maps_panel", context)


def _targets(context, settings):
    if settings.objects == 'SELECTED':
        objects = list(context.view_layer.objects.selected)
    else:
        objects = [o for o in context.scene.objects if o.visible_get()]
    return [o for o in objects if o.type in scene_io.BAKEABLE]


def refresh(context=None):
    """Compute the panel's figures for the context's scene now; returns the state."""
    context = context or bpy.context
    st = state(context)
    scene = context.scene
    if st is None or scene is None or not hasattr(scene, "shadow_maps"):
        return st
    t0 = time.perf_counter()
    settings = scene.shadow_maps
    depsgraph = context.evaluated_depsgraph_get()
    objects = _targets(context, settings)
    texels, seconds, nbytes, text = estimates.summary(objects, settings, depsgraph=depsgraph,
                                                      cached=True)
    stale = stale_objects(context, depsgraph)
    st.scene, st.n_objects, st.texels, st.text = scene.name, len(objects), float(texels), text
    st.warning = estimates.warning(seconds, nbytes) or ""
    st.n_stale = len(stale)
    st.stale = ", ".join(o.name for o in stale[:3]) + (", ..." if len(stale) > 3 else "")
    st.auto_mode = map_mode.resolve(settings, objects) if settings.map_mode == 'AUTO' else ""
    todo = uncounted(objects, settings, depsgraph)
    st.exact = not todo
    st.counting = any(_countable(o) for o in todo)
    st.computed_at, st.key = st.updates, settings_key(settings)
    st.refresh_ms = 1000.0 * (time.perf_counter() - t0)
    _redraw(context)
    return st


def uncounted(objects, settings, depsgraph):
    """The mesh objects whose exact texel count is not known yet."""
    return [o for o in objects if o.type == 'MESH'
            and estimates.laid_out_texels(o, settings, depsgraph, compute=False) is None]


def _countable(obj):
    return len(obj.data.polygons) <= COUNT_POLYGONS


def count_one(context=None, limit=True):
    """Lay out one object not counted yet (its exact texels, remembered; with
    ``limit``, one of at most :data:`COUNT_POLYGONS` polygons); returns False when
    none was left."""
    context = context or bpy.context
    settings = context.scene.shadow_maps
    depsgraph = context.evaluated_depsgraph_get()
    todo = [o for o in uncounted(_targets(context, settings), settings, depsgraph)
            if not limit or _countable(o)]
    if todo:
        estimates.laid_out_texels(todo[0], settings, depsgraph, compute=True)
    return bool(todo)


def _redraw(context):
    for window in getattr(context.window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type == 'PROPERTIES':
                area.tag_redraw()


def _timer():
    """The armed timer: waits for the updates to settle, then refreshes once."""
    st = state()
    if st is None:
        return None
    progress = getattr(bpy.context.window_manager, "shadow_maps_progress", None)
    if st.armed_at != st.updates or (progress is not None and progress.running):
        st.armed_at = st.updates               # still changing (or baking): wait
        return SETTLE
    if not st.current(bpy.context.scene):
        refresh()                              # the fast figures first
        return 0.05 if st.counting else None
    if count_one():                            # then the exact count, object by object
        return 0.05
    refresh()
    return None


def arm():
    """Make sure a refresh comes (the handler; the panel when it finds no figures)."""
    if not bpy.app.timers.is_registered(_timer):
        st = state()
        if st is not None:
            st.armed_at = st.updates
        bpy.app.timers.register(_timer, first_interval=SETTLE)


def disarm():
    """Cancel a pending refresh (unregister)."""
    if bpy.app.timers.is_registered(_timer):
        bpy.app.timers.unregister(_timer)


@bpy.app.handlers.persistent
def on_update(*_args):
    """``depsgraph_update_post`` and ``load_post``: the figures are out of date."""
    st = state()
    if st is None:
        return
    st.updates += 1
    if not bpy.app.background:
        arm()


classes = (ShadowMapsPanelState,)
pointers = ((bpy.types.WindowManager, "shadow_maps_panel", ShadowMapsPanelState),)
handlers = (("depsgraph_update_post", on_update), ("load_post", on_update))


def stale_objects(context, depsgraph):
    """The scene's baked mesh objects whose maps no longer fit their evaluated mesh."""
    return [o for o in context.scene.objects if o.type in scene_io.BAKEABLE and baked_state.has_bake(o)
            and mesh_layout.is_stale(o, depsgraph, cached=True)]
