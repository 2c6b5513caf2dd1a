"""The command line's guards: signals as a cancel, one bake per .blend, the save as
a transaction with the maps beside it (issue 32, findings 3, 4, 5 and 11).

- :class:`Signals`: SIGINT and SIGTERM raise :class:`Cancelled` (exit 130 / 143,
  "cancelled") in the command's own code; inside an operator or a file load
  (a ``bpy.ops`` call on the stack) they are only recorded, since Blender would
  print the exception's traceback and carry on half done: the bake operator polls
  ``window_manager.shadow_maps_progress.cancel`` between its steps and the command
  checks (:meth:`Signals.check`) after each such call; inside
  :meth:`Signals.deferred` (the .blend's save and the maps' commit) they wait for
  its end.
- :func:`bake_lock`: an exclusive lock per .blend (in this user's temporary
  folder, nothing beside the file); a second bake of the same file refuses with
  one line.
- :func:`saved_bake`: the maps of a ``--save`` bake are written in a transaction
  (:meth:`..core.map_files.MapFolder.begin`) whose generation the scene stores;
  committed only after the .blend's save, rolled back on any failure; what a killed
  run left is settled first, and Blender's ``<file>@`` of a cut save removed.
"""

import contextlib
import hashlib
import os
import signal
import stat
import tempfile

import bpy

from ..core import map_files
from . import map_images

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Cancelled(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; ``signum`` says which."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum

    @property
    def exit_code(self):
        return 128 + int(self.signum)


class Signals:
    """SIGINT / SIGTERM handlers for one command (:meth:`install`, :meth:`restore`)."""

    def __init__(self):
        self.received = None
        self._defer = 0
        self._old = {}

    def install(self):
        for sig in SIGNALS:
            self._old[sig] = signal.signal(sig, self._handle)
        if hasattr(signal, "pthread_sigmask"):   # blocked while Python and bpy started
            signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)   # (scripts/shadow_maps_cli.py)
        return self

    def restore(self):
        """The handlers as before (a command run inside another program leaves its
        signals as it found them: an ignored SIGTERM would be inherited by every
        process it starts later). ``scripts/shadow_maps_cli.py`` ignores signals
        itself once the command is over, while the process exits."""
        for sig, old in self._old.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        self._old = {}

    def _handle(self, signum, frame):
        if self.received is None:
            self.received = signum
        with contextlib.suppress(Exception):          # no window manager while loading
            bpy.context.window_manager.shadow_maps_progress.cancel = True
        if not self._defer and not _inside_operator(frame):
            raise Cancelled(self.received)

    def check(self):
        """Raise :class:`Cancelled` when a signal arrived."""
        if self.received is not None and not self._defer:
            raise Cancelled(self.received)

    @contextlib.contextmanager
    def deferred(self):
        """Signals inside wait until the block is done."""
        self._defer += 1
        try:
            yield
        finally:
            self._defer -= 1
        if not self._defer:
            self.check()


def _inside_operator(frame):
    """Whether a ``bpy.ops`` call (an operator, a file load with its handlers) is on
    the stack of ``frame``."""
    tail = os.path.join("bpy", "ops.py")
    while frame is not None:
        if frame.f_code.co_filename.endswith(tail):
            return True
        frame = frame.f_back
    return False


def lock_folder():
    """This user's folder of bake locks: ``<temp>/shadow_maps-locks-<uid>``, mode 0700,
    refused when it is a link or someone else's (nothing is written beside the .blend)."""
    uid = os.getuid() if hasattr(os, "getuid") else None
    folder = os.path.join(tempfile.gettempdir(),
                          f"shadow_maps-locks-{uid if uid is not None else os.getlogin()}")
    with contextlib.suppress(FileExistsError):
        os.mkdir(folder, 0o700)
    info = os.lstat(folder)
    if not stat.S_ISDIR(info.st_mode) or (uid is not None and info.st_uid != uid):
        raise map_files.MapFileError(f"{folder} is not this user's folder: remove it, then "
                                     "bake again")
    return folder


@contextlib.contextmanager
def bake_lock(blend_path):
    """Hold the bake lock of ``blend_path`` (a file in :func:`lock_folder` named by the
    hash of its real path); raises :class:`map_files.MapFileError` with one line
    when another bake of the file holds it."""
    real = os.path.realpath(blend_path)
    name = hashlib.sha1(real.encode("utf-8", "surrogateescape")).hexdigest()[:20]
    path = os.path.join(lock_folder(), f"{name}.lock")
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags, 0o600)
    except OSError as error:
        raise map_files.MapFileError(f"{path}: cannot make the bake lock "
                                     f"({error.strerror or error})") from None
    try:
        try:
            import fcntl                 # lazy: POSIX only
        except ImportError:              # Windows: no lock (docs/faults.md)
            fcntl = None
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                raise map_files.MapFileError(
                    f"{blend_path} is being baked by another run: wait for it to finish, "
                    "then bake again") from None
        yield path
    finally:
        os.close(fd)


def scene_folders(blend_path):
    """The :class:`MapFolder` of every scene of the open .blend."""
    return [map_images.maps_folder(blend_path, scene.name) for scene in bpy.data.scenes]


def settle(blend_path):
    """Settle what a killed run left beside ``blend_path`` (under the bake lock):
    each scene folder's journal (forward or back) and temporary files, and
    Blender's ``<file>@`` of a cut save. Returns the folders settled."""
    cut = os.path.abspath(blend_path) + "@"
    if os.path.isfile(cut) and not os.path.islink(cut):
        os.unlink(cut)
    return [f.folder for f in scene_folders(blend_path) if f.recover()]


@contextlib.contextmanager
def saved_bake(blend_path, signals):
    """The maps written inside are the new generation of every scene's folder; the
    caller saves the .blend inside :meth:`Signals.deferred` and calls the yielded
    ``commit()`` in the same block; anything else rolls the maps back."""
    scene = bpy.context.scene
    folders = [map_images.maps_folder(blend_path, scene.name)]
    made = [d for d in (folders[0].folder, os.path.dirname(folders[0].folder))
            if not os.path.isdir(d)]              # removed again on a rollback when empty
    scene[map_images.GENERATION_KEY] = folders[0].begin()
    state = {"saved": False}

    def commit():
        state["saved"] = True
        for folder in folders:
            folder.commit()
    try:
        yield commit
    except BaseException:
        if not state["saved"]:
            with signals.deferred():
                for folder in folders:
                    with contextlib.suppress(map_files.MapFileError, OSError):
                        folder.rollback()
                for d in made:
                    with contextlib.suppress(OSError):
                        os.rmdir(d)
        raise
