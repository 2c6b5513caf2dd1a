"""The settings' limits in one table: the properties (``addon/properties.py``), the
command line (``addon/cli.py``) and the bake's check of what a file or a script
stored (``addon/bake_checks.py``) all read :data:`SCENE` (issue 32 item 7, issue 36
item 6).  No ``bpy`` here.

An object's texel size override is stored as :data:`NO_OVERRIDE` (0) when it has
none; read back it is None (``mesh_layout.object_texel_size``, the one conversion:
every Python API spells "no override" None, per-face arrays hold the scene's
texel size); a set one obeys the scene texel size's limits.
"""
import math
from typing import NamedTuple

__all__ = ["Limit", "SCENE", "NO_OVERRIDE", "bounds", "problem", "stored_problem",
           "override_problem"]


class Limit(NamedTuple):
    """Closed range ``low <= value <= high`` (``high`` may be ``math.inf``)."""
    low: float
    high: float
    label: str
    unit: str = ""
    integer: bool = False
    #: Stored in radians (the panel shows degrees), given in degrees on the CLI.
    angle: bool = False


SCENE = {
    "cluster_angle": Limit(0.0, 89.0, "Cluster Angle", "degrees", angle=True),
    "cluster_epsilon": Limit(0.0, math.inf, "Weld Distance", "metres"),
    "chart_angle": Limit(0.0, 85.0, "Chart Angle", "degrees", angle=True),
    "texel_size": Limit(1e-4, math.inf, "Texel Size", "metres"),
    "max_resolution": Limit(2, 16384, "Max Map Size", "texels", True),
    "margin": Limit(1, 16, "Margin", "texels", True),
    "atlas_size": Limit(64, 16384, "Atlas Size", "texels", True),
    "shadow_quality": Limit(0.1, 64.0, "Shadow Quality"),
    "supersample": Limit(1, 4, "Texel Samples", "", True),
    "edge_samples": Limit(1, 8, "Edge Samples", "", True),
    "indirect_threshold": Limit(1e-5, 0.5, "Unshot Light"),
    "indirect_bounces": Limit(1, 1000, "Max Bounces", "", True),
    "hemicube_resolution": Limit(8, 256, "Hemicube Resolution", "cells", True),
}
#: The stored value of an object's texel size override meaning "the scene's".
NO_OVERRIDE = 0.0


def bounds(name):
    """``min`` / ``max`` keyword arguments of a Blender property for setting ``name``."""
    lim = SCENE[name]
    scale = math.radians if lim.angle else (int if lim.integer else float)
    out = {"min": scale(lim.low)}
    if lim.high != math.inf:
        out["max"] = scale(lim.high)
    return out


def stored_problem(name, stored):
    """:func:`problem` for the value a property stores (angles in radians)."""
    if SCENE[name].angle:
        try:
            stored = math.degrees(float(stored))
        except (TypeError, ValueError, OverflowError):
            pass
    return problem(name, stored)


def _range_text(lim):
    unit = f" {lim.unit}" if lim.unit else ""
    kind = "a whole number" if lim.integer else "a finite number"
    if lim.high == math.inf:
        return f"{kind} of at least {lim.low:g}{unit}"
    return f"{kind} from {lim.low:g} to {lim.high:g}{unit}"


def problem(name, value):
    """A whole sentence saying why ``value`` is not a usable ``name``, or None."""
    lim = SCENE[name]
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        number = math.nan
    fine = math.isfinite(number) and lim.low <= number <= lim.high and (
        not lim.integer or number == int(number))
    if fine:
        return None
    shown = f"{value:.6g}" if isinstance(value, float) else repr(value)
    return f"{lim.label} is {shown}: it must be {_range_text(lim)}."


def override_problem(value):
    """:func:`problem` for an object's texel size override as
    ``mesh_layout.object_texel_size`` reads it (None is fine: the scene's)."""
    if value is None:
        return None
    text = problem("texel_size", value)
    return None if text is None else text[:-1].replace(
        "Texel Size is", "its Texel Size Override is") + ", or 0 for the scene's."
