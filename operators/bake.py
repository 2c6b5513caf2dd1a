"""Bake light into shadow maps (modal with progress in the UI, synchronous headless).

Direct light first; then, with ``scene.shadow_maps.indirect``, the bounces, shown
in the viewport as they spread (the maps are re-hooked about once a second).
"""

import math
import time

import bpy

from ..addon import bake_session, estimates, farm, scene_io

#: Seconds between viewport updates of the indirect light.
PREVIEW_SECONDS = 1.0
#: A progress line is printed at least this often (seconds) while the bake runs.
LINE_SECONDS = 5.0
#: Phases of the indirect pass: Esc there keeps the maps so far (Keep Partial Bake);
#: in the light groups' bakes it keeps the full bake, without groups.
KEEPS = ('PREPARE', 'INDIRECT', 'GATHER', 'GROUPS')


def one_line(error):
    """An exception as one line for a report: a BakeError's message, else
    "Bake failed: <type>: <first line>"."""
    text = (str(error).strip().splitlines() or [""])[0]
    if isinstance(error, bake_session.BakeError):
        return text
    if isinstance(error, farm.FarmError):      # lost connection, worker error
        return f"Farm bake failed: {text}"
    return f"Bake failed: {type(error).__name__}: {text}" if text else \
        f"Bake failed: {type(error).__name__}"


def _workers(context):
    addon = context.preferences.addons.get(__package__.rpartition(".")[0])
    return addon.preferences.workers if addon is not None else 0


#: The bake operators' hidden options (shared with the farm bake).
CONFIRMED = bpy.props.BoolProperty(
    name="Confirmed", description="The user agreed to a long or large bake",
    default=False, options={'SKIP_SAVE', 'HIDDEN'})
PACK = bpy.props.BoolProperty(
    name="Pack Maps", description="Keep the maps packed in the .blend and write no "
    "files, even beside a saved .blend (the command line without --save)",
    default=False, options={'SKIP_SAVE', 'HIDDEN'})


class SHADOW_MAPS_OT_bake(bpy.types.Operator):
    """Bake light and shadows of the scene into shadow map images on the objects"""

    bl_idname = "shadow_maps.bake"
    bl_label = "Bake Shadow Maps"
    bl_options = {'REGISTER', 'UNDO'}

    confirmed: CONFIRMED
    pack: PACK

    @classmethod
    def poll(cls, context):
        problem = scene_io.targets_problem(context, bakeable=True)
        if problem:
            cls.poll_message_set(problem)
            return False
        if context.window_manager.shadow_maps_progress.running:
            cls.poll_message_set("A bake is running")
            return False
        return True

    def _start(self, context, timeout=None):
        objects = scene_io.target_objects(context, context.scene.shadow_maps.objects, bakeable=True)
        self.session = bake_session.BakeSession(context, objects, workers=_workers(context),
                                                pack=self.pack)
        self.iterator = self.session.steps(timeout=timeout)

    def _finish(self, context, stopped=False):
        if bpy.app.background:
            self.session.on_line = lambda text: print(f"shadow_maps: {text}", flush=True)
        result = self.session.finish()
        for warning in self.session.warnings:
            self.report({'WARNING'}, warning)
        extra = ""
        ind = getattr(self.session, "indirect", None)
        if ind is not None and hasattr(ind, "solver"):
            how = "hemicube" if ind.form_factors == "hemicube" else "analytic factors"
            extra = (f", indirect light {ind.solver.shots} shots ({how}), "
                     f"{100 * ind.unshot_fraction:.2f} % unshot"
                     + (" (stopped early)" if stopped else ""))
        if self.session.ledger_text():
            extra += f"; {self.session.ledger_text()}"
        share = context.scene.shadow_maps.last_bake_world_share
        if share > 0:
            extra += f", world {100 * share:.1f} % of the direct light"
        self.report({'INFO'}, f"Baked {result.texels:,} texels of {len(self.session.objects)} "
                    f"object(s) in {context.scene.shadow_maps.last_bake_seconds:.1f} s{extra}")
        return {'FINISHED'}

    def _line(self, done, total):
        """One progress line (None when nothing new is worth printing: the same
        step of the same phase, less than :data:`LINE_SECONDS` after the last)."""
        session = self.session
        phase = session.phase
        eta = session.eta(done)
        left = f", {eta:.0f} s left" if eta is not None else ""
        if phase == 'LAYOUT':
            key = (phase, 0 if done < total else 1)
            text = f"preparing the maps ({done}/{total} steps)"
        elif phase == 'DIRECT':
            percent = int(100 * done / max(total, 1))
            key = (phase, percent // 10)
            text = f"bake {percent:3d}% ({done:,}/{total:,} texels{left})"
        elif phase == 'PREPARE':
            key = (phase, done // 250)
            text = f"indirect light: preparing elements and patches {done / 10:.0f}%{left}"
        elif phase == 'VISIBLE':
            key = (phase, done // 250)
            text = f"finding texels inside geometry {done / 10:.0f}%{left}"
        elif phase == 'INDIRECT':
            key = (phase, int(-4 * math.log10(max(session.unshot, 1e-9))))
            text = f"indirect light: {100 * session.unshot:.2f} % unshot{left}"
        elif phase == 'GROUPS':
            key = (phase, done)
            text = f"light group {done} of {total}"
        else:
            key = (phase, done // 250)
            text = f"indirect light: refining texels {done / 10:.0f}%{left}"
        now = time.perf_counter()
        if key == self._last and now - self._printed < LINE_SECONDS:
            return None
        self._last, self._printed = key, now
        return text

    def execute(self, context):
        """Synchronous bake (background mode, scripts): prints progress lines; in the
        UI after the confirmation of a long bake: the modal bake."""
        if self.confirmed and not bpy.app.background and context.window is not None:
            return self._modal(context)
        self.session = None
        try:
            self._start(context)
            self._last, self._printed = None, time.perf_counter()
            progress = context.window_manager.shadow_maps_progress
            for done, total in self.iterator:
                if progress.cancel:             # SIGINT / SIGTERM on the command line
                    self.session.rollback()
                    self.report({'WARNING'}, "Bake cancelled; the scene is unchanged")
                    return {'CANCELLED'}
                line = self._line(done, total)
                if line:
                    print(f"shadow_maps: {line}", flush=True)
            return self._finish(context)
        except Exception as error:   # any failure: the scene as before, one line
            return self._fail(error)
        except BaseException:
            if self.session is not None:
                self.session.rollback()
            raise

    def _fail(self, error):
        """Roll the bake back and report ``error`` in one line; returns CANCELLED."""
        session = getattr(self, "session", None)
        if session is not None:
            try:
                session.rollback()
            except Exception as inner:    # keep the first error's message
                print(f"shadow_maps: rollback failed: {inner}", flush=True)
        self.report({'ERROR'}, one_line(error))
        return {'CANCELLED'}

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        if not self.confirmed:
            objects = scene_io.target_objects(context, context.scene.shadow_maps.objects, bakeable=True)
            _, seconds, nbytes, text = estimates.summary(objects, context.scene.shadow_maps,
                                                         _workers(context), exact=True)
            why = estimates.warning(seconds, nbytes)
            if why:
                self.confirmed = True           # the confirmation runs execute()
                return context.window_manager.invoke_confirm(
                    self, event, title="Bake Shadow Maps?", message=f"This bake {why} ({text}).",
                    confirm_text="Bake", icon='WARNING')
        return self._modal(context)

    def _modal(self, context):
        self.session = None
        try:
            self._start(context, timeout=0.0)
        except Exception as error:
            return self._fail(error)
        progress = context.window_manager.shadow_maps_progress
        progress.running, progress.done, progress.total, progress.eta = True, 0, self.session.total, -1
        progress.phase, progress.unshot = 'DIRECT', 1.0
        self._shown = 0.0
        context.window_manager.progress_begin(0, max(self.session.total, 1))
        self.timer = context.window_manager.event_timer_add(0.05, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _end_ui(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self.timer)
        wm.progress_end()
        wm.shadow_maps_progress.running = False
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        for area in context.screen.areas if context.screen else ():
            area.tag_redraw()

    def modal(self, context, event):
        session = self.session
        if event.type == 'ESC':
            self._end_ui(context)
            if session.phase in KEEPS and context.scene.shadow_maps.cancel_keeps:
                try:
                    return self._finish(context, stopped=True)
                except Exception as error:
                    return self._fail(error)
            session.rollback()
            self.report({'WARNING'}, "Bake cancelled; the scene is unchanged")
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        try:
            done, total = next(self.iterator)
            if session.phase in ('INDIRECT', 'GATHER') and (
                    time.perf_counter() - self._shown > PREVIEW_SECONDS):
                session.preview()
                self._shown = time.perf_counter()
        except StopIteration:
            self._end_ui(context)
            try:
                return self._finish(context)
            except Exception as error:
                return self._fail(error)
        except Exception as error:
            self._end_ui(context)
            return self._fail(error)
        progress = context.window_manager.shadow_maps_progress
        eta = session.eta(done)
        progress.done, progress.total, progress.eta = done, total, -1 if eta is None else eta
        progress.phase = session.phase
        progress.unshot = getattr(session, "unshot", 1.0)
        context.window_manager.progress_update(done if session.phase == 'DIRECT' else 0)
        if context.workspace is not None:
            self._last, self._printed = None, 0.0
            context.workspace.status_text_set(
                f"Shadow Maps: {self._line(done, total)} (Esc "
                + ("stops" if session.phase in KEEPS else "cancels") + ")")
        for area in context.screen.areas if context.screen else ():
            if area.type in ('PROPERTIES', 'VIEW_3D'):
                area.tag_redraw()
        return {'RUNNING_MODAL'}


classes = (SHADOW_MAPS_OT_bake,)
