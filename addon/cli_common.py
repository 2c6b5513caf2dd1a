"""What the command line's commands share: the one-line error, files in and out.

:class:`CommandError` (a failure the user can act on, printed as one line by
``cli.main``), option types checked where they are parsed (:func:`number`,
:func:`setting`: the limits of ``addon/limits.py``), opening the input
(:func:`open_input`), writing outputs (:func:`save_blend`, :func:`write_output`,
never through a link: :func:`check_target`) and running an operator with its
report turned into that line (:func:`run_operator`, :func:`run_signalled`).
"""

import argparse
import math
import os

import bpy

from .limits import SCENE

__all__ = ["BLEND_EXTENSIONS", "HTF_EXTENSIONS", "CommandError", "number", "setting", "limit",
           "extension_of", "open_input", "first_line", "run_operator", "run_signalled",
           "save_blend", "write_output", "require", "check_target"]

BLEND_EXTENSIONS = (".blend",)


HTF_EXTENSIONS = (".htf", ".hpf")


class CommandError(Exception):
    """A failure the user can act on; printed as one line."""


def number(kind, low=None, high=None, low_open=False):
    """An argparse ``type``: a finite ``kind`` (int or float) in [low, high] (low
    excluded with ``low_open``); the message names the range, argparse the option."""
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{'a whole number' if kind is int else 'a number'} is needed, got {text!r}")
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"a finite number is needed, got {text!r}")
        if (low is not None and (value <= low if low_open else value < low)) or (
                high is not None and value > high):
            if high is None:
                bound = f"above {low:g}" if low_open else f"at least {low:g}"
            else:
                bound = f"from {low:g} to {high:g}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {text!r}")
        return value
    parse.__name__ = kind.__name__      # argparse's "invalid <name> value" wording
    return parse


def setting(name, kind=None, low=None):
    """:func:`number` with the limits of scene setting ``name`` (``addon/limits.py``);
    ``low`` replaces the lowest value (``--bounces 0``: direct only)."""
    lim = SCENE[name]
    kind = kind or (int if lim.integer else float)
    high = lim.high if math.isfinite(lim.high) else None
    return number(kind, lim.low if low is None else low, high)


def limit(name):
    """The :class:`.limits.Limit` of scene setting ``name``."""
    return SCENE[name]


def extension_of(path):
    """The file extension of ``path``, lower case (``.blend``, ``.htf`` ...)."""
    return os.path.splitext(path)[1].lower()


def open_input(path):
    """Load a .blend (replacing the session) or import an HTF/HPF into an empty one."""
    if not os.path.isfile(path):
        raise CommandError(f"{path}: no such file")
    ext = extension_of(path)
    if ext in BLEND_EXTENSIONS:
        try:
            bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False)
        except RuntimeError as error:   # empty, not a .blend, truncated
            raise CommandError(f"{path}: cannot be opened as a .blend file "
                               f"({first_line(error)})") from None
    elif ext in HTF_EXTENSIONS:
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        run_operator(bpy.ops.import_scene.htf, filepath=os.path.abspath(path))
    else:
        raise CommandError(f"{path}: expected a .blend, .htf or .hpf file")


def first_line(error):
    """The one line that says what went wrong: a report's first line, or the last
    line of a Python traceback that an operator let through."""
    lines = [l.strip() for l in str(error).strip().splitlines() if l.strip()]
    # Blender's report prefix only ("Error: ..."), never "ValueError: " cut to "Value"
    lines = [l[len("Error: "):] if l.startswith("Error: ") else l for l in lines]
    if any("Traceback" in l for l in lines):
        lines = lines[-1:]
    return lines[0] if lines else type(error).__name__


def run_operator(op, **kwargs):
    """Run an operator, turning its error reports into a CommandError."""
    try:
        result = op(**kwargs)
    except RuntimeError as error:  # bpy raises RuntimeError carrying the ERROR report
        raise CommandError(first_line(error)) from None
    if 'FINISHED' not in result:
        raise CommandError(f"{op.idname_py()} was cancelled")
    return result


def run_signalled(args, op, **kwargs):
    """:func:`run_operator`; a signal that arrived inside it (Blender turns the
    exception into an error report) is the cancel it was."""
    signals = getattr(args, "signals", None)
    try:
        result = run_operator(op, **kwargs)
    except CommandError:
        if signals is not None:
            signals.check()
        raise
    if signals is not None:
        signals.check()
    return result


def save_blend(path=None):
    """Save the session as ``path`` (None: where it was opened from), without the
    ``.blend1`` backup Blender would write beside it (a file nobody asked for);
    never through a link."""
    target = path or bpy.data.filepath
    check_target("saving", target)
    bpy.context.preferences.filepaths.save_version = 0
    try:
        if path is None:
            bpy.ops.wm.save_mainfile(compress=False)
        else:
            bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(path), compress=False)
    except RuntimeError as error:       # a full disk reads "... Success" in Blender's words
        reason = first_line(error)
        reason = "" if reason.rstrip(".").endswith("Success") else f" ({reason})"
        raise CommandError(f"{target}: the .blend could not be saved{reason}; check the "
                           "free disk space and that the folder may be written (nothing "
                           "was changed)") from None


def write_output(path):
    ext = extension_of(path)
    if ext in BLEND_EXTENSIONS:
        save_blend(path)
    elif ext in HTF_EXTENSIONS:
        run_operator(bpy.ops.export_scene.htf, filepath=os.path.abspath(path),
                      triangulate=ext == ".htf")
    else:
        raise CommandError(f"{path}: expected a .blend, .htf or .hpf output")


def require(path, extensions):
    if not os.path.isfile(path):
        raise CommandError(f"{path}: no such file")
    if extension_of(path) not in extensions:
        raise CommandError(f"{path}: expected one of {', '.join(extensions)}")


def check_target(option, path):
    from ..core import safe_write   # lazy: what this command needs
    try:
        safe_write.check_target(path)
    except OSError as error:
        raise CommandError(f"{option} {path}: {error}") from None
