"""Plain form: project records as builtins and numpy arrays, without pickles.

A bake's input travels to worker processes and farm workers as a ``.npz``
file (:func:`save_plain`, loaded with ``allow_pickle=False``): dataclasses,
named tuples and functions of this core package are written by name (module
relative to the package, so any alias of it resolves them), arrays as
entries, everything else as JSON.  :func:`hash_plain` is the content hash
tasks and caches are keyed by.

Nothing here imports Blender.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import math

import numpy as np

from . import executors as executors_mod

__all__ = ["to_plain", "from_plain", "hash_plain", "save_plain", "load_plain"]


def _core_sub(modname):
    """``X`` for a module of this core package (any alias), else None."""
    pkg = __package__ or ""
    for root in {pkg, executors_mod.ALIAS}:
        if root and modname.startswith(root + "."):
            return modname[len(root) + 1:]
    return None


def _resolve(kind_mod, name):
    if kind_mod.startswith("core:"):
        mod = importlib.import_module("." + kind_mod[5:], __package__)
    else:
        mod = importlib.import_module(kind_mod)
    obj = mod
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def _modref(modname):
    sub = _core_sub(modname)
    return "core:" + sub if sub is not None else modname


def to_plain(obj):
    if obj is None or isinstance(obj, (bool, int, float, str, np.ndarray)):
        return obj
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {"__kind__": "dict",
                "items": [[to_plain(k), to_plain(v)] for k, v in obj.items()]}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        cls = type(obj)
        return {"__kind__": "dataclass", "module": _modref(cls.__module__),
                "name": cls.__qualname__,
                "fields": {f.name: to_plain(getattr(obj, f.name))
                           for f in dataclasses.fields(obj)}}
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):
        cls = type(obj)
        return {"__kind__": "namedtuple", "module": _modref(cls.__module__),
                "name": cls.__qualname__,
                "fields": {k: to_plain(v) for k, v in zip(obj._fields, obj)}}
    if isinstance(obj, (list, tuple)):
        return {"__kind__": type(obj).__name__, "items": [to_plain(v) for v in obj]}
    if callable(obj) and hasattr(obj, "__qualname__") and hasattr(obj, "__module__"):
        return {"__kind__": "function", "module": _modref(obj.__module__),
                "name": obj.__qualname__}
    raise TypeError(f"cannot send {type(obj).__name__} to a worker")


def from_plain(obj):
    if not isinstance(obj, dict):
        return obj
    kind = obj.get("__kind__")
    if kind == "dict":
        return {from_plain(k): from_plain(v) for k, v in obj["items"]}
    if kind == "list":
        return [from_plain(v) for v in obj["items"]]
    if kind == "tuple":
        return tuple(from_plain(v) for v in obj["items"])
    if kind == "function":
        return _resolve(obj["module"], obj["name"])
    if kind in ("dataclass", "namedtuple"):
        cls = _resolve(obj["module"], obj["name"])
        vals = {k: from_plain(v) for k, v in obj["fields"].items()}
        if kind == "namedtuple":
            return cls(**vals)
        init = {f.name for f in dataclasses.fields(cls) if f.init}
        inst = cls(**{k: v for k, v in vals.items() if k in init})
        for k, v in vals.items():
            if k not in init:
                object.__setattr__(inst, k, v)
        return inst
    if kind is None and not obj:
        return {}
    raise ValueError(f"bad plain object {kind!r}")


def _split_arrays(obj, arrays):
    if isinstance(obj, np.ndarray):
        arrays.append(obj)
        return {"__array__": len(arrays) - 1}
    if isinstance(obj, dict):
        return {k: _split_arrays(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_split_arrays(v, arrays) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return {"__float__": repr(obj)}
    return obj


def _join_arrays(obj, arrays):
    if isinstance(obj, dict):
        if "__array__" in obj and len(obj) == 1:
            return arrays[obj["__array__"]]
        if "__float__" in obj and len(obj) == 1:
            return float(obj["__float__"])
        return {k: _join_arrays(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_join_arrays(v, arrays) for v in obj]
    return obj


def hash_plain(plain):
    arrays = []
    meta = json.dumps(_split_arrays(plain, arrays), sort_keys=True)
    h = hashlib.sha1(meta.encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_plain(path, plain):
    arrays = []
    meta = json.dumps(_split_arrays(plain, arrays))
    np.savez(path, __meta__=np.array(meta),
             **{f"a{k}": a for k, a in enumerate(arrays)})


def load_plain(path):
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["__meta__"]))
        n = sum(1 for k in z.files if k.startswith("a"))
        arrays = [z[f"a{k}"] for k in range(n)]
    return _join_arrays(meta, arrays)
