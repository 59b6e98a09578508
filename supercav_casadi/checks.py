"""The one checker of numbers entering the package's Python entry points.

Every solver, allocator and generated-code binding takes its numeric arguments
through :func:`real_vector`, :func:`real_scalar`, :func:`flag` and
:func:`count`, so that a bad argument is refused the same way everywhere: a
``ValueError`` whose message begins with the argument's name, never a
``TypeError`` or ``OverflowError`` from numpy or ctypes, and never a silent
conversion. Refused: ``None``, ``bool`` (a flag is not a number), ``str`` and
``bytes``, complex values (numpy would keep only the real part), integers too
large for a double (``10**400``), objects that are not numbers, wrong shapes,
and -- unless the caller allows them (``finite=False``, where a status reports
them, as in the allocators' C API) -- NaN and infinities.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = ["real_array", "real_vector", "real_scalar", "flag", "count"]


def _kind(v) -> str | None:
    """Why the scalar ``v`` is not a real number, or None if it is one."""
    if v is None:
        return "None"
    if isinstance(v, (bool, np.bool_)):
        return "a bool"
    if isinstance(v, (str, bytes)):
        return "a string"
    if isinstance(v, (complex, np.complexfloating)):
        return "complex"
    if isinstance(v, numbers.Integral):
        try:
            float(v)
        except OverflowError:
            return "too large for a double"
        return None
    if isinstance(v, (numbers.Real, np.floating)):
        return None
    return f"a {type(v).__name__}" if type(v).__name__[0] not in "aeiou" else f"an {type(v).__name__}"


def _as_array(name: str, v) -> np.ndarray:
    """``v`` as a float array, refusing anything that is not made of real numbers."""
    if isinstance(v, (list, tuple)):
        # numpy folds a bool or an int among floats into a float array: look at the items
        stack = [v]
        while stack:
            for item in stack.pop():
                if isinstance(item, (list, tuple)):
                    stack.append(item)
                elif not isinstance(item, np.ndarray):
                    why = _kind(item)
                    if why is not None:
                        raise ValueError(f"{name} must hold real numbers, got {why} ({_short(item)})")
    if v is None or isinstance(v, (bool, np.bool_, str, bytes, complex, dict, set)):
        raise ValueError(f"{name} must be real numbers, got {_kind(v) or type(v).__name__} ({_short(v)})")
    try:
        a = np.asarray(v)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{name} must be real numbers, got {type(v).__name__} ({exc})") from None
    if a.dtype.kind == "O":
        for item in a.ravel():
            why = _kind(item)
            if why is not None:
                raise ValueError(f"{name} must hold real numbers, got {why} ({_short(item)})")
        try:
            return a.astype(float)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ValueError(f"{name} must hold real numbers ({exc})") from None
    if a.dtype.kind not in "iuf":
        what = {"b": "bools", "c": "complex numbers", "U": "strings", "S": "strings"}.get(a.dtype.kind,
                                                                                    f"dtype {a.dtype}")
        raise ValueError(f"{name} must be real numbers, got {what}")
    return a.astype(float, copy=False)


def _short(v) -> str:
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."


def _finite(name: str, a: np.ndarray, labels=None) -> None:
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        where = f"[{labels[i]}]" if labels is not None else (f"[{i}]" if a.ndim else "")
        raise ValueError(f"{name}{where} = {a.ravel()[i]} must be finite")


def real_array(name: str, v, finite: bool = True) -> np.ndarray:
    """``v`` as a float array of any shape; ValueError naming ``name`` if it is not real numbers."""
    a = _as_array(name, v)
    if finite:
        _finite(name, a)
    return a


def real_vector(name: str, v, n: int, finite: bool = True, labels=None) -> np.ndarray:
    """``v`` as a contiguous float array of shape ``(n,)``; ValueError naming ``name`` otherwise.

    A row or column of that length (e.g. a CasADi DM of shape (n, 1)) is accepted.
    ``finite=False`` lets NaN and inf through (the caller reports them as a status);
    ``labels``: entry names for the message.
    """
    a = _as_array(name, v)
    if a.ndim == 2 and a.size == n and 1 in a.shape:
        a = a.ravel()
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got shape {a.shape}")
    if finite:
        _finite(name, a, labels)
    return np.ascontiguousarray(a)


def real_scalar(name: str, v, finite: bool = True) -> float:
    """``v`` as a float (a one-element array is accepted); ValueError naming ``name`` otherwise."""
    why = _kind(v) if not isinstance(v, (np.ndarray, list, tuple)) else None
    if why is not None and not why.startswith("a ") or why in ("a bool", "a string"):
        # other objects (a CasADi DM, a 0-d array-like) are looked at as arrays below
        raise ValueError(f"{name} must be a real number, got {why} ({_short(v)})")
    a = _as_array(name, v)
    if a.size != 1:
        raise ValueError(f"{name} must be one number, got shape {a.shape}")
    r = float(a.reshape(()))
    if finite and not math.isfinite(r):
        raise ValueError(f"{name} = {r} must be finite")
    return r


def flag(name: str, v) -> bool:
    """A yes/no option: ``True`` or ``False`` only (not 1, "yes" or NaN)."""
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {_short(v)}")
    return bool(v)


def count(name: str, v, minimum: int = 0) -> int:
    """An integer option >= ``minimum`` (not a bool, a float or a string)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {_short(v)}")
    return int(v)
