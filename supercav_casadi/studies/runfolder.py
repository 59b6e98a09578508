"""Run folders: write, read, JSON conversion, atomic writes, CSV, NPZ, manifests.

A run folder (:func:`write_run`, :func:`read_run`) holds ``config.json``,
``timeseries.npz`` (:func:`run_arrays`, the one NPZ layout of a run, also of
each Monte Carlo run), ``timeseries.csv``, ``summary.json`` and figures.

Every file is written under a temporary name in its folder and renamed into
place, so an interrupted study never leaves a partial file under its final
name. A study folder holds ``manifest.json``: the resolved configuration of
the study and its hash; resuming (or re-running) into a folder whose manifest
differs is refused (:class:`ManifestMismatch`) unless the caller starts fresh.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import __version__, verify

if TYPE_CHECKING:
    from ..model import VehicleModel
    from ..simulation.runner import SimResult
    from ..simulation.scenario import Scenario

__all__ = [
    "write_run",
    "run_arrays",
    "read_run",
    "read_run_arrays",
    "result_from_arrays",
    "figures_into",
    "jsonable",
    "atomic_write_bytes",
    "atomic_write_text",
    "write_json",
    "read_json",
    "write_csv",
    "write_npz",
    "read_npz",
    "npz_ok",
    "file_digest",
    "manifest",
    "ManifestMismatch",
    "differences",
    "prepare_study_folder",
    "check_manifest",
    "MANIFEST",
]

MANIFEST = "manifest.json"


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_MODE = _file_mode()  # what open() would give; mkstemp's own is 0600


def jsonable(o):
    """Plain JSON types from dataclasses, NumPy scalars and non-finite floats (as strings). A dataclass
    field with ``metadata={"omit_empty": True}`` is left out while empty (``Scenario.law_gains``)."""
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return {f.name: jsonable(getattr(o, f.name)) for f in dataclasses.fields(o)
                if not (f.metadata.get("omit_empty") and not getattr(o, f.name))}
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, (np.floating, np.integer)):
        return jsonable(o.item())
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, float) and not math.isfinite(o):
        return str(o)
    if isinstance(o, Path):
        return str(o)
    return o


def atomic_write_bytes(path: str | Path, data: bytes, fsync: bool = False) -> Path:
    """Write ``data`` to a temporary file beside ``path`` and rename it into place (``fsync``: on disk first),
    with the permissions ``open()`` would give (:func:`supercav_casadi.verify.atomic_bytes`)."""
    path = Path(path)
    verify.atomic_bytes(path, data, fsync=fsync, mode=_MODE, suffix=".tmp")
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj) -> Path:
    """JSON (2-space indent) through :func:`jsonable`, atomically."""
    return atomic_write_text(path, json.dumps(jsonable(obj), indent=2))


def read_json(path: str | Path):
    """Parsed JSON, or None when the file is missing or damaged."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def write_csv(path: str | Path, header: list[str], rows) -> Path:
    """CSV with a header; ``rows`` are sequences (in header order) or dicts (missing keys empty)."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(header)
    for r in rows:
        w.writerow([r.get(k, "") for k in header] if isinstance(r, dict) else r)
    return atomic_write_text(path, buf.getvalue())


def write_npz(path: str | Path, **arrays) -> Path:
    """Compressed NPZ, atomically (the one NPZ format of a run: named arrays)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def read_npz(path: str | Path) -> dict:
    """All arrays of an NPZ file as a dict (ValueError when damaged or missing)."""
    try:
        with np.load(path) as d:
            return {k: d[k] for k in d.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise ValueError(f"{path}: damaged or missing run file ({exc})") from None


def npz_ok(path: str | Path, keys=()) -> bool:
    """True when ``path`` is a readable NPZ holding ``keys`` (checks its zip directory and CRCs)."""
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if not all(f"{k}.npy" in names for k in keys):
                return False
            return z.testzip() is None
    except (OSError, zipfile.BadZipFile, ValueError, EOFError):
        return False


def file_digest(path: str | Path | None) -> str | None:
    """SHA-256 of a file's bytes (None for no file)."""
    if path is None:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _hash(config: dict) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()


def manifest(study: str, config: dict) -> dict:
    """The manifest of a study: what was asked (resolved), the package version, and its hash."""
    config = jsonable(dict(config, study=study, package_version=__version__))
    return {"config": config, "hash": _hash(config)}


class ManifestMismatch(ValueError):
    """A study folder already holds a study made with other settings."""


def _describe(a, b, key: str, limit: int = 3) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                out.extend(_describe(a.get(k), b.get(k), f"{key}.{k}", limit))
        return out
    return [f"{key} {_shown(a, key)} there, {_shown(b, key)} here"]


#: Manifest fields kept in SI radians, shown in the units of the command line: (suffix, factor, unit).
_SHOWN_UNITS = (("yaw_rate", math.degrees(1.0), "deg/s"), ("noise_q", math.degrees(1.0), "deg/s"),
                ("_max", math.degrees(1.0), "deg"), ("heading", math.degrees(1.0), "deg"))


def _shown(v, key: str) -> str:
    """A manifest value as the user wrote it: radians in deg or deg/s, numbers to 6 significant digits."""
    leaf = key.rsplit(".", 1)[-1]
    for suffix, factor, unit in _SHOWN_UNITS:
        if leaf.endswith(suffix) and (suffix != "_max" or leaf.startswith("delta_")) and (
                isinstance(v, (int, float)) and not isinstance(v, bool)
                or isinstance(v, list) and all(isinstance(x, (int, float)) for x in v)):
            conv = [x * factor for x in v] if isinstance(v, list) else v * factor
            return _rounded(conv) + f" {unit}"
    return _rounded(v)


def _rounded(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list) and v and all(isinstance(x, float) for x in v):
        return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
    s = json.dumps(v)
    return s if len(s) <= 120 else s[:105] + f"... ({len(s)} chars)"


def differences(old: dict, new: dict) -> list[str]:
    """One short text per top-level field that differs (nested fields named)."""
    out = []
    for k in sorted(set(old) | set(new)):
        if old.get(k) != new.get(k):
            parts = _describe(old.get(k), new.get(k), k)
            out.append(", ".join(parts[:3]) + (f" (+{len(parts) - 3} more)" if len(parts) > 3 else ""))
    return out


def check_manifest(folder: str | Path, man: dict | None = None) -> dict:
    """The manifest of the study in ``folder``, checked: a JSON object whose ``config`` hashes to its
    ``hash``. Else :class:`ManifestMismatch` in one line: damaged, or edited (naming the fields that
    differ from ``man``, the manifest of the study at hand, when given)."""
    mpath = Path(folder) / MANIFEST
    if not mpath.is_file():
        raise ManifestMismatch(f"{folder}: no readable {MANIFEST} (not a study folder)")
    old = read_json(mpath)
    if not (isinstance(old, dict) and isinstance(old.get("config"), dict) and isinstance(old.get("hash"), str)):
        raise ManifestMismatch(f"{mpath}: damaged (not the JSON manifest of a study: a config and its hash); "
                               "use --fresh to start over or another --out")
    if _hash(old["config"]) != old["hash"]:
        if man is not None and man["hash"] == old["hash"]:
            diff = differences(old["config"], man["config"])
            what = f"{'; '.join(diff)}, where 'here' is the configuration its hash stands for"
        elif man is not None:
            diff = differences(old["config"], man["config"])
            what = f"nor is it this study's: {'; '.join(diff) or 'only its hash differs'}"
        else:
            what = "its hash is of another configuration"
        raise ManifestMismatch(f"{mpath}: edited: its configuration no longer matches its own hash ({what}); "
                               "restore it, or use --fresh to start over")
    return old


def _own(child: Path) -> bool:
    """The study lock (:mod:`.lock`): not part of a study's contents."""
    return child.name == "study.lock"


def prepare_study_folder(out: str | Path, man: dict, fresh: bool = False) -> Path:
    """Make ``out`` ready for a study with manifest ``man``.

    A new or empty folder gets the manifest. A folder with the same manifest
    is resumed (or re-run). A folder with a different manifest is refused
    with one line naming what differs, unless ``fresh``: then its previous
    study (everything in it) is removed first. So is a manifest that is
    damaged or was edited (its configuration no longer hashes to its hash,
    :func:`check_manifest`). A folder that is not empty
    and holds no manifest (files of an older version, or not a study) is
    refused, ``fresh`` or not: nothing that this package did not write is removed.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mpath = out / MANIFEST
    if not mpath.exists():
        if any(not _own(c) for c in out.iterdir()):
            raise ManifestMismatch(f"{out} is not empty and holds no {MANIFEST} (not a study of this "
                                   f"version); choose another --out or empty it")
        old = None
    else:
        old = None if fresh else check_manifest(out, man)
    if fresh and mpath.exists():
        for child in out.iterdir():
            if _own(child):
                continue
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
        old = None
    if old is not None and old.get("hash") != man["hash"]:
        diff = differences(old.get("config", {}), man["config"])
        raise ManifestMismatch(
            f"{out} holds a {old.get('config', {}).get('study', '')} study made with other settings "
            f"({'; '.join(diff) or 'its manifest is damaged'}); use --fresh to start over or another --out")
    if old is None:
        write_json(mpath, man)
    return out


# ---------------------------------------------------------------- run folders
def run_arrays(res: "SimResult") -> dict:
    """The one NPZ layout of a run (run folders and Monte Carlo runs alike): the series and their names."""
    # deferred: the layouts import CasADi and the closed loop its whole tree; the rows are read without them
    from ..layout import DEFLECTIONS, STATE
    from ..simulation.closed_loop import LOG

    return dict(t=res.t, x=res.x, delta=res.delta, adaptive=res.adaptive, log=res.log,
                state_names=np.array(STATE.names), deflection_names=np.array(DEFLECTIONS.names),
                log_names=np.array(LOG.names),
                path_xz=res.path_xz if res.path_xz is not None else np.zeros((0, 2)))


def read_run_arrays(path: str | Path, path_xz=None) -> "SimResult":
    """A :class:`SimResult` from an NPZ of :func:`run_arrays` (ValueError when damaged)."""
    return result_from_arrays(read_npz(path), path_xz)


def result_from_arrays(d: dict, path_xz=None) -> "SimResult":
    """A :class:`SimResult` from the arrays of :func:`run_arrays` (a run's NPZ, or a kept series of a study)."""
    # deferred: the runner imports CasADi and the closed loop; the rows are read without them
    from ..simulation.runner import SimResult

    if path_xz is None and "path_xz" in d and len(d["path_xz"]):
        path_xz = d["path_xz"]
    return SimResult(t=d["t"], x=d["x"], delta=d["delta"], adaptive=d["adaptive"], log=d["log"], path_xz=path_xz)


def read_run(folder: str | Path) -> "SimResult":
    """The run written by :func:`write_run` into ``folder``, with its summary."""
    folder = Path(folder)
    res = read_run_arrays(folder / "timeseries.npz")
    summary = read_json(folder / "summary.json")
    if not isinstance(summary, dict):
        raise ValueError(f"{folder / 'summary.json'}: damaged or missing")
    res.summary = summary
    res.stopped = summary.get("stopped", "")
    return res


def figures_into(out: Path, draw) -> None:
    """Draw figures into a temporary folder and rename them into ``out`` (no partial PNG under its name)."""
    with tempfile.TemporaryDirectory(prefix=".figures-", dir=out) as tmp:
        draw(Path(tmp))
        for f in sorted(Path(tmp).iterdir()):
            if f.is_file():
                os.replace(f, out / f.name)


def write_run(out: str | Path, model: "VehicleModel", scenario: "Scenario", res: "SimResult", figures: bool = True,
              extra: dict | None = None) -> Path:
    """Write one run folder (see the module docstring). Returns its path."""
    # deferred: CasADi/NumPy only on this path (start-up of the light modules that import this one)
    import casadi as ca

    from ..layout import DEFLECTIONS, STATE
    from ..simulation.closed_loop import LOG

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config = {
        "package": f"supercav_casadi {__version__}",
        "casadi": ca.__version__,
        "vehicle": jsonable(model.params),
        "effects": jsonable(model.effects),
        "scenario": jsonable(scenario),
        "state_layout": list(STATE.names),
        "deflection_layout": list(DEFLECTIONS.names),
        "log_layout": list(LOG.names),
    }
    if extra:
        config["extra"] = jsonable(extra)
    write_json(out / "config.json", config)
    write_npz(out / "timeseries.npz", **run_arrays(res))
    n = len(res.log)
    rows = ([f"{res.t[k]:.6g}"] + [f"{v:.9g}" for v in res.x[k]] + [f"{v:.9g}" for v in res.delta[k + 1]]
            + [f"{v:.9g}" for v in res.log[k]] for k in range(n))
    write_csv(out / "timeseries.csv", ["t"] + list(STATE.names) + list(DEFLECTIONS.names) + list(LOG.names), rows)
    write_json(out / "summary.json", res.summary)
    if figures and n > 1:
        # deferred: matplotlib only when figures are drawn
        from ..plotting.sim import plot_run

        figures_into(out, lambda d: plot_run(res, d, limits_deg=np.degrees(model.params.deflection_limits)))
    return out
