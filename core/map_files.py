"""Map files on disk: the folder Shadow Maps writes EXR maps into, and its record.

A :class:`MapFolder` is ``//shadow_maps/<scene>`` beside a saved .blend
(:func:`scene_folder`) or the CLI's ``--out``. File names are unique per image: a
name that is not a safe file name as it stands (``a/b``) gets 8 hex digits of its
hash (``a_b 1f3e...``), and a name already used in the folder by another image or
.blend file gets one too (:meth:`MapFolder.plan`). A map is ``<stem>.exr``, or
``<stem>.<UDIM>.exr`` per tile.

A ``MapFolder`` never writes through a symbolic link, and never replaces a file it
did not write: the folder's hidden record ``.shadow_maps.json`` (:data:`MANIFEST`)
lists each file written (image, .blend, SHA-256); a file of a map's name that is not
listed, or changed since, is refused with a message naming it (a file not listed
that the caller *adopts* — the open .blend's own baked images load it — is taken as
Shadow Maps': maps written before the record existed). Files go to a temporary file
in the folder, then ``os.replace``; all of a write's files before the record.

A write is a transaction (issue 32): a journal (:data:`JOURNAL`) lists, before
any file moves, each new file's temporary name, the backup of the file it
replaces and the record as it was. :meth:`MapFolder.commit` drops the backups,
:meth:`MapFolder.rollback` puts the old files and record back. A caller that
saves a .blend with the maps opens the journal first (:meth:`MapFolder.begin`,
with a *generation* it also stores in the .blend) and commits after the save;
a journal left by a killed run is settled by the next write or
:meth:`MapFolder.recover`: forward when the .blend holds its generation, else
back. Leftover temporary files go with it. Files are made with the user's umask.

Pure Python (no ``bpy``): what a map's bytes are is the caller's business
(``addon/results.py`` reads them from Blender images).
"""

import contextlib
import hashlib
import json
import os
import secrets

from .safe_write import TEMP_PREFIX, TEMP_SUFFIX, write_bytes, write_temp

#: The record of the files Shadow Maps wrote into a folder (hidden, JSON): file name
#: -> {"blend": .blend file name ('' never saved), "image": image name, "stem", "sha256"}.
MANIFEST = ".shadow_maps.json"
MANIFEST_FORMAT = "shadow_maps files"
#: The open transaction of a folder (hidden, JSON; see the module doc).
JOURNAL = ".shadow_maps.journal"
BACKUP_PREFIX = ".shadow_maps_old_"


class MapFileError(Exception):
    """A map file that must not be written (a link, a user's file); one line, with
    what to do."""


def safe_filename(name):
    """``name`` usable as a file or folder name on every system (spaces are kept)."""
    cleaned = "".join("_" if c in '<>:"/\\|?*' or ord(c) < 32 else c for c in name)
    cleaned = cleaned.strip(" .")
    return cleaned or "_"


def scene_folder(blend_filepath, scene_name):
    """Absolute folder of a scene's stored maps: ``<blend dir>/shadow_maps/<scene>``."""
    return os.path.join(os.path.dirname(os.path.abspath(blend_filepath)), "shadow_maps",
                        safe_filename(scene_name))


def _hashed_stems(name):
    """The hashed stems of ``name``, in order: its safe form plus 8 hex digits of the
    name's SHA-1, then the same with ``-2`` ... ``-99``."""
    base = safe_filename(name)[:80].rstrip(" .")
    digest = hashlib.sha1(name.encode("utf-8")).hexdigest()[:8]
    yield f"{base} {digest}"
    for k in range(2, 100):
        yield f"{base} {digest}-{k}"


def map_stem(name):
    """The file stem of image ``name``: the name itself when it is a safe file name,
    else its safe form plus 8 hex digits of the name's SHA-1, so that names which
    differ only in unsafe characters (``a/b`` and ``a_b``) never share a file."""
    safe = safe_filename(name)
    if safe == name and len(safe.encode()) <= 120:
        return safe
    return next(_hashed_stems(name))


def stem_of(filename):
    """The stem of a map file name: ``<stem>.exr`` or ``<stem>.<tile>.exr``."""
    stem = filename[:-4] if filename.endswith(".exr") else filename
    head, dot, tail = stem.rpartition(".")
    return head if dot and tail.isdigit() else stem


def _sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _write_json(path, data):
    """``data`` as JSON at ``path``, whole (:func:`.safe_write.write_bytes`)."""
    write_bytes(path, json.dumps(data, indent=1).encode("utf-8"))


def _no_link(path):
    if os.path.islink(path):
        raise MapFileError(f"{path} is a symbolic link: Shadow Maps never writes through "
                           f"links; remove the link (or choose another folder) and bake again")


class MapFolder:
    """One folder Shadow Maps writes maps into (see the module doc).

    Parameters
    ----------
    folder : path
    blend : str
        The .blend file name the maps belong to ('' never saved), kept in the record.
    root : path, optional
        No folder component below ``root`` may be a symbolic link.
    adopt : iterable of path
        Files taken as Shadow Maps' although the record does not list them.
    """

    def __init__(self, folder, blend="", root=None, adopt=(), generation=None):
        self.folder = os.path.abspath(folder)
        #: the generation the open .blend holds (None: none), for :meth:`recover`
        self.generation = generation
        self.blend = blend
        self.root = os.path.abspath(root) if root else None
        #: absolute paths of files this .blend's own bakes show (a folder written before
        #: the record existed, or whose record was deleted): not a user's file
        self.adopt = {os.path.normcase(os.path.abspath(p)) for p in adopt}

    # -- checks (nothing written)
    def _check_folder(self):
        path = self.folder
        if self.root is not None:
            rel = os.path.relpath(path, self.root)
            parts = [] if rel == "." else rel.split(os.sep)
            for k in range(1, len(parts) + 1):
                _no_link(os.path.join(self.root, *parts[:k]))
        if os.path.lexists(path) and not os.path.isdir(path):
            raise MapFileError(f"{path} is not a folder: choose another path for the maps")

    def _manifest_path(self):
        return os.path.join(self.folder, MANIFEST)

    def manifest(self):
        """{file name: entry} of what Shadow Maps wrote here ({} when nothing)."""
        path = self._manifest_path()
        if not os.path.lexists(path):
            return {}
        _no_link(path)
        try:
            with open(path, encoding="utf-8") as handle:
                data = json.load(handle)
            files = data["files"] if data.get("format") == MANIFEST_FORMAT else None
            if not isinstance(files, dict):
                raise ValueError("not a Shadow Maps record")
        except (OSError, ValueError, KeyError, AttributeError, TypeError) as error:
            raise MapFileError(f"{path}: unreadable record of the maps ({error}); delete it "
                               "(files it listed are then treated as your own)") from None
        return {k: v for k, v in files.items() if isinstance(v, dict)}

    def plan(self, names):
        """File stems of images ``names`` here: {name: stem}, unique per image
        (case-insensitively) against each other and against files written here for
        other images or other .blend files."""
        self._check_folder()
        others = {}            # stem (casefold) -> owner, from the record
        for filename, entry in self.manifest().items():
            stem = entry.get("stem") or stem_of(filename)
            others.setdefault(stem.casefold(), (entry.get("blend", ""), entry.get("image", "")))
        taken, out = set(), {}
        # names that are safe file names first, so that they keep their own name when
        # they can (in sorted order: of "Cube" and "cube", "Cube"); then the others
        ordered = sorted(set(names), key=lambda n: (map_stem(n) != n, n))
        for name in ordered:
            owner = (self.blend, name)
            candidates = [name] if map_stem(name) == name else []
            for candidate in [*candidates, *_hashed_stems(name)]:
                key = candidate.casefold()
                if key in taken or others.get(key, owner) != owner:
                    continue
                taken.add(key)
                out[name] = candidate
                break
            else:
                raise MapFileError(f"{self.folder}: no free file name for '{name}'")
        return out

    def check(self, filenames):
        """Refuse (MapFileError) when any of ``filenames`` may not be written here."""
        self._check_folder()
        record = self.manifest()
        journal = self.journal() if os.path.isdir(self.folder) else None
        pending = {f: item["entry"] for f, item in (journal or {}).get("files", {}).items()}
        for filename in filenames:
            path = os.path.join(self.folder, filename)
            if not os.path.lexists(path):
                continue
            _no_link(path)
            if not os.path.isfile(path):
                raise MapFileError(f"{path} is in the way of a map (not a file): move it "
                                   "away and bake again")
            entry = record.get(filename) or pending.get(filename)
            if entry is None and os.path.normcase(path) in self.adopt:
                continue
            if entry is None:
                raise MapFileError(f"{path} was not written by Shadow Maps: move or rename "
                                   "it, then bake again (it is never overwritten)")
            digest = _sha256(path)
            if digest != entry.get("sha256") and digest != pending.get(filename, {}).get(
                    "sha256"):
                raise MapFileError(f"{path} has changed since Shadow Maps wrote it: move or "
                                   "rename it (or delete it), then bake again")

    def check_stems(self, stems):
        """:meth:`check` for every file a map of these stems may use (``<stem>.exr``,
        ``<stem>.<tile>.exr``), before the bake knows its page count."""
        stems = set(stems)
        wanted = {f"{stem}.exr" for stem in stems}
        if os.path.isdir(self.folder):
            wanted.update(filename for filename in os.listdir(self.folder)
                          if filename.endswith(".exr") and stem_of(filename) in stems)
        self.check(sorted(wanted))

    def check_names(self, names):
        """Refuse (MapFileError) before a bake when maps of images ``names`` could not
        be written here: :meth:`check_stems` of their :meth:`plan`."""
        self.check_stems(self.plan(names).values())

    # -- transactions
    def _journal_path(self):
        return os.path.join(self.folder, JOURNAL)

    def journal(self):
        """The open transaction (dict) or None."""
        path = self._journal_path()
        if not os.path.lexists(path):
            return None
        _no_link(path)
        try:
            with open(path, encoding="utf-8") as handle:
                data = json.load(handle)
            if not isinstance(data.get("files"), dict):
                raise ValueError("no files")
        except (OSError, ValueError, AttributeError) as error:
            # written atomically: unreadable means not ours or a disk fault; files it
            # would name are still checked against the record
            raise MapFileError(f"{path}: unreadable record of an interrupted bake "
                               f"({error}); delete it and bake again") from None
        return data

    def begin(self, generation=None):
        """Open a transaction that :meth:`write` joins and :meth:`commit` ends.
        Returns its generation (a new random one when None)."""
        self._check_folder()
        os.makedirs(self.folder, exist_ok=True)
        self.recover()
        generation = generation or secrets.token_hex(8)
        _write_json(self._journal_path(),
                    {"generation": generation, "pid": os.getpid(), "record": None,
                     "files": {}})
        self.generation = generation
        return generation

    def _joinable(self, journal):
        return (journal is not None and journal.get("pid") == os.getpid()
                and journal.get("generation") == self.generation)

    def recover(self):
        """Settle a transaction another run left: forward when this folder's
        :attr:`generation` is the journal's (its .blend was saved), else back; then
        remove leftover temporary files. Returns 'forward', 'back' or None."""
        journal = self.journal() if os.path.isdir(self.folder) else None
        done = None
        if journal is not None and not self._joinable(journal):
            if journal.get("generation") == self.generation and self.generation:
                self.commit()
                done = "forward"
            else:
                self.rollback()
                done = "back"
        if os.path.isdir(self.folder) and self.journal() is None:
            for name in os.listdir(self.folder):
                if (name.startswith(TEMP_PREFIX) and name.endswith(TEMP_SUFFIX)) or \
                        name.startswith(BACKUP_PREFIX):
                    with contextlib.suppress(OSError):
                        os.unlink(os.path.join(self.folder, name))
        return done

    def commit(self):
        """End the transaction: the new files and record stay, backups go."""
        journal = self.journal()
        if journal is None:
            return
        record = dict(journal["record"] if journal["record"] is not None else self.manifest())
        for filename, item in journal["files"].items():
            path = os.path.join(self.folder, filename)
            temp = os.path.join(self.folder, item["temp"])
            if os.path.lexists(temp) and not os.path.lexists(path):
                os.replace(temp, path)
            record[filename] = item["entry"]
        if journal["files"]:
            self._write_manifest(record)
        for item in journal["files"].values():
            for name in (item["temp"], item["backup"]):
                with contextlib.suppress(OSError):
                    if name:
                        os.unlink(os.path.join(self.folder, name))
        os.unlink(self._journal_path())

    def rollback(self):
        """Undo the transaction: the old files and record back, the new ones gone."""
        journal = self.journal()
        if journal is None:
            return
        for filename, item in journal["files"].items():
            path = os.path.join(self.folder, filename)
            backup = os.path.join(self.folder, item["backup"]) if item["backup"] else None
            if backup and os.path.lexists(backup):
                os.replace(backup, path)
            elif not item["backup"] and os.path.isfile(path) and not os.path.islink(path) \
                    and _sha256(path) == item["entry"]["sha256"]:
                os.unlink(path)                # a new file of this bake, none before
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(self.folder, item["temp"]))
        if journal["record"] is not None:
            self._write_manifest(journal["record"])
        os.unlink(self._journal_path())

    # -- writing
    def write(self, files, progress=None):
        """Write ``files`` [(file name, bytes, image name)] (all or none: temporary
        files first, then each moved into place), then the record, in a transaction
        (its own, committed here, or the one :meth:`begin` opened). Returns the paths.
        ``progress(done, total)``, when given, is called after each file is staged."""
        self._check_folder()
        os.makedirs(self.folder, exist_ok=True)
        journal = self.journal()
        if not self._joinable(journal):
            self.recover()
            journal = None
        self.check([filename for filename, _, _ in files])
        staged = []
        try:
            for filename, data, image in files:
                temp = write_temp(self.folder, data)
                staged.append((temp, filename, image, hashlib.sha256(data).hexdigest()))
                if progress is not None:
                    progress(len(staged), len(files))
        except BaseException:
            for temp, *_ in staged:
                with contextlib.suppress(OSError):
                    os.unlink(temp)
            raise
        own = journal is None
        if own:
            journal = {"generation": None, "pid": os.getpid(), "record": None, "files": {}}
        if journal["record"] is None:
            journal["record"] = self.manifest()
        paths = []
        for temp, filename, image, digest in staged:
            old = journal["files"].get(filename)
            path = os.path.join(self.folder, filename)
            backup = old["backup"] if old else (
                BACKUP_PREFIX + filename if os.path.lexists(path) else None)
            journal["files"][filename] = {
                "temp": os.path.basename(temp), "backup": backup,
                "entry": {"blend": self.blend, "image": image, "stem": stem_of(filename),
                          "sha256": digest}}
            paths.append(path)
        _write_json(self._journal_path(), journal)   # before anything moves
        record = dict(journal["record"])
        for temp, filename, image, digest in staged:
            path = os.path.join(self.folder, filename)
            item = journal["files"][filename]
            backup = item["backup"] and os.path.join(self.folder, item["backup"])
            if backup and not os.path.lexists(backup) and os.path.lexists(path):
                os.replace(path, backup)
            os.replace(temp, path)
            record[filename] = item["entry"]
        self._write_manifest(record)
        if own:
            self.commit()
        return paths

    def _write_manifest(self, record):
        _write_json(self._manifest_path(),
                    {"format": MANIFEST_FORMAT, "version": 1,
                     "files": dict(sorted(record.items()))})

    def write_maps(self, names, files_of, progress=None):
        """Write the maps ``names`` here under their planned stems.

        Parameters
        ----------
        names : iterable of str
            Image names.
        files_of : callable
            ``files_of(name, stem)`` -> [(file name, bytes)] of one map.
        progress : callable, optional
            ``progress(done, total)`` after each file is staged (:meth:`write`).

        Returns
        -------
        dict
            {name: (stem, [paths written])}.
        """
        names = list(dict.fromkeys(names))
        stems = self.plan(names)
        files = [(filename, data, name) for name in names
                 for filename, data in files_of(name, stems[name])]
        paths = self.write(files, progress)
        by_name = {name: (stems[name], []) for name in names}
        for (_, _, name), path in zip(files, paths):
            by_name[name][1].append(path)
        return by_name
