"""The farm from Blender: online access, the scheduler from preferences, clear errors.

Connecting goes through :func:`connect`, which refuses while Blender's online
access is off (``bpy.app.online_access``) and turns every failure into a
:class:`FarmError` with a one-line reason.  Nothing here imports Dask at
module level (``core.farm`` imports it when connecting).
"""

import os
import time

import bpy

from ..core import farm as core_farm

FarmError = core_farm.FarmError
#: Environment variable with the scheduler address (used when preferences have none).
SCHEDULER_ENV = "SHADOW_MAPS_SCHEDULER"
DEFAULT_SCHEDULER = "tcp://127.0.0.1:8786"


def preferences(context=None):
    """The add-on preferences, or None (the add-on is not registered as an add-on)."""
    context = context or bpy.context
    addon = context.preferences.addons.get(__package__.rpartition(".")[0])
    return addon.preferences if addon is not None else None


def settings(context=None, scheduler=""):
    """``{"address", "cache", "timeout"}`` from the override, preferences and environment."""
    prefs = preferences(context)
    address = (scheduler or (prefs.farm_scheduler if prefs else "")
               or os.environ.get(SCHEDULER_ENV, "") or DEFAULT_SCHEDULER)
    cache_dir = bpy.path.abspath(prefs.farm_cache_dir) if prefs and prefs.farm_cache_dir else ""
    use_cache = prefs.farm_use_cache if prefs else True
    return {"address": address, "cache": (cache_dir or True) if use_cache else None,
            "timeout": float(prefs.farm_timeout) if prefs else core_farm.DEFAULT_TIMEOUT}


def check_online_access():
    """FarmError unless Blender allows online access."""
    if not bpy.app.online_access:
        raise FarmError("online access is disabled: enable Preferences > System > Network > "
                        "Allow Online Access (or start Blender with --online-mode) to bake "
                        "on a farm")


def connect(farm):
    """A connected :class:`core.farm.DaskExecutor`.

    Parameters
    ----------
    farm : str or dict
        Scheduler address, or :func:`settings`' dict.
    """
    farm = {"address": farm} if isinstance(farm, str) else dict(farm)
    check_online_access()
    return core_farm.DaskExecutor(farm["address"], timeout=farm.get("timeout", core_farm.DEFAULT_TIMEOUT),
                                  cache=farm.get("cache", True))


class StatusLine:
    """Farm progress for a status bar, at most one scheduler query per ``every`` s."""

    def __init__(self, executor, every=1.0):
        self.executor, self.every = executor, every
        self._last, self._text = 0.0, ""

    def text(self):
        now = time.perf_counter()
        if now - self._last >= self.every:
            self._last = now
            p = self.executor.progress()
            self._text = (f"farm: {p['done']} / {p['submitted']} tasks, {p['busy']} / "
                          f"{p['workers']} workers busy"
                          + (f", {p['cached']} from cache" if p["cached"] else ""))
        return self._text
