"""What the farm client trusts: a per-user secret, keyed task names, tagged results.

Dask attaches a submission to a task already held under the same key, so a
key anyone can compute lets another client of the scheduler plant its own
function or result there ("key squatting", issue 32).  Three defences:

- content keys (task, scene) are an HMAC of the content under the user's
  :func:`secret` (sessions of one user still share tasks and the disk cache;
  other users cannot guess the names);
- per-session names (functions, shared data) carry a random token;
- every face task returns :func:`tag` of its result under a nonce the client
  sent with it, checked before the result is used or cached; cache entries
  carry the same tag under the secret.

Nothing here imports Dask or Blender.  Why and how far it holds: docs/farm.md.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import pathlib
import secrets as secrets_mod
import sys

import numpy as np

__all__ = ["SECRET_ENV", "secret", "secret_path", "keyed", "tag", "token"]

#: Environment variable naming the secret's file (default :func:`secret_path`).
SECRET_ENV = "SHADOW_MAPS_FARM_SECRET"


def secret_path():
    """The secret's file: ``$SHADOW_MAPS_FARM_SECRET``, else the user config folder
    (Linux ``$XDG_CONFIG_HOME/shadow_maps/farm_secret``, macOS
    ``~/Library/Application Support/shadow_maps/farm_secret``, Windows
    ``%APPDATA%\\shadow_maps\\farm_secret``)."""
    env = os.environ.get(SECRET_ENV)
    if env:
        return pathlib.Path(env).expanduser()
    home = pathlib.Path.home()
    if sys.platform == "win32":
        base = pathlib.Path(os.environ.get("APPDATA") or home / "AppData" / "Roaming")
    elif sys.platform == "darwin":
        base = home / "Library" / "Application Support"
    else:
        base = pathlib.Path(os.environ.get("XDG_CONFIG_HOME") or home / ".config")
    return base / "shadow_maps" / "farm_secret"


def secret(path=None):
    """This user's 32-byte farm secret (bytes), made on first use.

    The file is created mode 0600 with ``O_EXCL | O_NOFOLLOW`` (never through a
    link); a file that is not 64 hex digits is an OSError naming it."""
    path = pathlib.Path(path) if path else secret_path()
    try:
        text = _read(path)
    except FileNotFoundError:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
        try:
            fd = os.open(path, flags, 0o600)
        except FileExistsError:             # another session made it meanwhile
            text = _read(path)
        else:
            text = secrets_mod.token_hex(32)
            with os.fdopen(fd, "w") as f:
                f.write(text + "\n")
    text = text.strip()
    if len(text) != 64 or any(c not in "0123456789abcdef" for c in text):
        raise OSError(f"{path}: not a Shadow Maps farm secret (64 hex digits); delete it "
                      "to make a new one")
    return bytes.fromhex(text)


def _read(path):
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(path, flags)
    with os.fdopen(fd, "r") as f:
        return f.read(200)


def keyed(key_secret, text, n=40):
    """Hex HMAC-SHA256 of ``text`` (str) under ``key_secret`` (bytes), ``n`` digits."""
    return hmac.new(key_secret, str(text).encode(), hashlib.sha256).hexdigest()[:n]


def token():
    """A fresh random name part (32 hex digits) for per-session task names."""
    return secrets_mod.token_hex(16)


def tag(key_secret, key, arrays):
    """Hex HMAC-SHA256 under ``key_secret`` (bytes or str) of ``key`` and ``arrays``
    (a sequence of array-likes or None: each one's dtype, shape and bytes)."""
    if isinstance(key_secret, str):
        key_secret = key_secret.encode()
    h = hmac.new(key_secret, str(key).encode() + b"\0", hashlib.sha256)
    for a in arrays:
        if a is None:
            h.update(b"none\0")
            continue
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def same(a, b):
    """Constant-time comparison of two tags (str)."""
    return hmac.compare_digest(str(a), str(b))
