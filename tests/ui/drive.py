"""The Blender side of the real-window UI test (scripts/ui_window.py drives it).

Runs inside Debian's Blender 4.3 (its own Python 3.13) with the extension enabled:

    blender -b --factory-startup --python drive.py -- build OUT.blend
        the Cornell box sample, every object a target, 5 cm texels, saved;
    blender OUT.blend --python drive.py -- drive DIR
        in a window: the Properties editor widened and on the Render tab, scrolled
        to the Shadow Maps panel, the 3D view in Material Preview from the camera;
        then every 0.2 s it runs the commands the driver appends to DIR/commands
        (one JSON object a line) and writes DIR/state.json: the areas' rectangles
        (pixels from the top left), the bake's progress, the objects' bake state,
        the panel's figures, and the Python errors seen (sys.excepthook, and the
        reports of the window manager's operators).

Nothing here clicks or types: the driver does, with real X events (xdotool).
"""
import json
import os
import sys
import traceback

import bpy

ARGS = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
MODULE = "bl_ext.user_default.shadow_maps"
ERRORS = []
REDRAW_MS = {}


def _hook(kind, value, tb):
    ERRORS.append("".join(traceback.format_exception(kind, value, tb)))
    sys.__excepthook__(kind, value, tb)


def enable():
    import addon_utils
    if not addon_utils.check(MODULE)[1]:
        bpy.ops.preferences.addon_enable(module=MODULE)
    return sys.modules[MODULE]


def build(path):
    enable()
    bpy.context.preferences.view.show_splash = False
    bpy.ops.wm.save_userpref()           # no first-run Quick Setup in the window
    sys.path.insert(0, "/opt/shadow_maps/sample_blends")
    import build_samples
    scene = build_samples.build_cornell_box()
    scene.shadow_maps.objects = 'ALL'
    scene.shadow_maps.texel_size = 0.05
    bpy.ops.wm.save_as_mainfile(filepath=path)


def _area(kind):
    return next((a for a in bpy.context.window.screen.areas if a.type == kind), None)


def _rect(area):
    """(x, y, width, height) of an area in screen pixels from the top left."""
    win = bpy.context.window
    return [area.x, win.height - area.y - area.height, area.width, area.height]


def _region(area, kind='WINDOW'):
    return next(r for r in area.regions if r.type == kind)


def swap():
    """The Properties editor in the big area (its labels read whole), the 3D view in
    the Properties editor's place (area_move needs the pointer off every region)."""
    big, small = _area('VIEW_3D'), _area('PROPERTIES')
    big.type, small.type = 'PROPERTIES', 'VIEW_3D'


def setup():
    props, view = _area('PROPERTIES'), _area('VIEW_3D')
    props.spaces[0].context = 'RENDER'
    shading = view.spaces[0].shading
    shading.type = 'MATERIAL'
    shading.use_scene_lights = shading.use_scene_world = False   # no live light
    view.spaces[0].region_3d.view_perspective = 'CAMERA'
    view.spaces[0].overlay.show_overlays = False
    timeline = _area('DOPESHEET_EDITOR')
    if timeline is not None:
        timeline.type = 'INFO'                     # the reports, in view
    bpy.context.preferences.view.show_splash = False


def scroll_bottom():
    props = _area('PROPERTIES')
    region = _region(props)
    with bpy.context.temp_override(window=bpy.context.window, area=props, region=region):
        for _ in range(40):
            bpy.ops.view2d.scroll_down(deltay=200)


def state():
    wm = bpy.context.window_manager
    scene = bpy.context.scene
    from importlib import import_module
    results = import_module(MODULE + ".addon.results")
    progress = wm.shadow_maps_progress
    panel = wm.shadow_maps_panel
    meshes = [o for o in scene.objects if o.type == 'MESH']
    return dict(
        areas={a.type: _rect(a) for a in bpy.context.window.screen.areas},
        window=[bpy.context.window.width, bpy.context.window.height],
        progress=dict(running=progress.running, phase=progress.phase, done=progress.done,
                      total=progress.total),
        has_bake=sum(results.has_bake(o) for o in meshes),
        is_baked=sum(results.is_baked(o) for o in meshes), meshes=len(meshes),
        panel=dict(text=panel.text, current=panel.current(scene), exact=panel.exact,
                   stable=panel.current(scene) and not panel.counting),
        last_bake_texels=scene.shadow_maps.last_bake_texels,
        last_bake_map_mode=scene.shadow_maps.last_bake_map_mode,
        errors=list(ERRORS), reports=reports(), redraw_ms=dict(REDRAW_MS))


def reports():
    """The window's reports, as the Info editor (the timeline's place) lists them."""
    info = _area('INFO')
    if info is None:
        return []
    wm = bpy.context.window_manager
    with bpy.context.temp_override(window=bpy.context.window, area=info,
                                   region=_region(info)):
        bpy.ops.info.select_all(action='SELECT')
        bpy.ops.info.report_copy()
        bpy.ops.info.select_all(action='DESELECT')
    return [line for line in wm.clipboard.splitlines() if line.strip()]


def run(command):
    name = command["do"]
    if name == "set":
        for key, value in command["values"].items():
            setattr(bpy.context.scene.shadow_maps, key, value)
        for area in bpy.context.window.screen.areas:   # as the UI redraws after an edit
            area.tag_redraw()
    elif name == "scroll_bottom":
        scroll_bottom()
    elif name == "add_grid":            # 2 n² triangles, out of the camera's view
        n = command.get("n", 224)
        bpy.ops.mesh.primitive_grid_add(x_subdivisions=n, y_subdivisions=n, size=10.0,
                                        location=(0.0, 0.0, -20.0))
    elif name == "redraw_ms":           # Blender's own redraw timer, the Properties region
        props = _area('PROPERTIES')
        n = command.get("iterations", 20)
        with bpy.context.temp_override(window=bpy.context.window, area=props,
                                       region=_region(props)):
            import time
            t0 = time.perf_counter()
            bpy.ops.wm.redraw_timer(type='DRAW', iterations=n)
            REDRAW_MS[command["label"]] = 1000.0 * (time.perf_counter() - t0) / n
    elif name == "quit":
        bpy.ops.wm.quit_blender()


class Driver:
    def __init__(self, folder):
        self.folder = folder
        self.done = 0
        self.stage = 0

    def tick(self):
        try:
            if self.stage < 2:
                (swap, setup)[self.stage]()
                self.stage += 1
                return 1.0           # let the areas draw before the next stage
            path = os.path.join(self.folder, "commands")
            lines = open(path).read().splitlines() if os.path.exists(path) else []
            for line in lines[self.done:]:
                self.done += 1
                run(json.loads(line))
            data = state()
            data["commands_done"] = self.done
            tmp = os.path.join(self.folder, "state.json.tmp")
            with open(tmp, "w") as fh:
                json.dump(data, fh)
            os.replace(tmp, os.path.join(self.folder, "state.json"))
        except Exception:
            ERRORS.append(traceback.format_exc())
            print(ERRORS[-1], flush=True)
            with open(os.path.join(self.folder, "state.json"), "w") as fh:
                json.dump(dict(errors=ERRORS, commands_done=self.done, panel={}), fh)
        return 0.2


if __name__ == "__main__":
    sys.excepthook = _hook
    if ARGS[:1] == ["build"]:
        build(ARGS[1])
    elif ARGS[:1] == ["drive"]:
        enable()
        driver = Driver(ARGS[1])
        bpy.app.timers.register(driver.tick, first_interval=1.0, persistent=True)
