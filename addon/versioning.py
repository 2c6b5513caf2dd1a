"""Settings of files saved by earlier versions: angles stored in degrees.

Up to issue 35 *Cluster Angle* and *Chart Angle* were plain numbers in degrees; they
are now ``subtype='ANGLE'`` properties, stored in radians. A file saved by this
version carries ``settings_version`` 1 (set before every save); on loading a file
without it, angle values the file stored are converted from degrees.
"""

import math

import bpy

#: The settings' storage version written into saved files.
VERSION = 1
ANGLES = ("cluster_angle", "chart_angle")


def upgrade(scene):
    """Convert one scene's stored angle settings from degrees; True if it changed."""
    settings = getattr(scene, "shadow_maps", None)
    if settings is None or settings.settings_version >= VERSION:
        return False
    changed = False
    for name in ANGLES:
        if settings.is_property_set(name):
            value = getattr(settings, name)
            setattr(settings, name, math.radians(value) if math.isfinite(value) else value)
            changed = True
    settings.settings_version = VERSION
    return changed


@bpy.app.handlers.persistent
def on_load(*_args):
    for scene in bpy.data.scenes:
        upgrade(scene)


@bpy.app.handlers.persistent
def on_save(*_args):
    for scene in bpy.data.scenes:
        settings = getattr(scene, "shadow_maps", None)
        if settings is not None and settings.settings_version < VERSION:
            settings.settings_version = VERSION


handlers = (("load_post", on_load), ("save_pre", on_save))
