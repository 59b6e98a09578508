"""``supercav report DIR``: a study's summary from its folder (:func:`study_summary`)."""

from __future__ import annotations

from pathlib import Path

from . import runfolder as rf
from .engine import study_wall_time
from .registry import entry
from .store import read_study

__all__ = ["study_summary"]


def study_summary(folder) -> dict:
    """``supercav report DIR``: a study's summary from its folder.

    For a batch study the numbers are recomputed from the store's rows
    (:func:`.store.read_study`) by its registry entry (:mod:`.registry`), so
    they are what the table holds; the other entries (workers, paths) come
    from its ``summary.json``, its wall times from its
    :data:`.engine.WALL_TIME` record (:func:`.engine.study_wall_time`).
    A ``supercav reproduce`` folder (no manifest, a ``report.json``) gives
    ``study = "reproduce"`` and its report; a ``supercav tune`` folder (its ``summary.json``
    over the stores under it) ``study = "tune"`` and that summary. A folder that does not exist or
    holds neither is refused in one line (ValueError).
    """
    folder = Path(folder)
    if not folder.exists():
        raise ValueError(f"{folder}: does not exist")
    if not folder.is_dir():
        raise ValueError(f"{folder}: is a file, not a study folder")
    if not (folder / rf.MANIFEST).is_file():
        rep = rf.read_json(folder / "report.json")
        if isinstance(rep, dict) and isinstance(rep.get("table"), list):  # a `supercav reproduce` folder
            return {"study": "reproduce", "folder": str(folder), "manifest_hash": None, "rows": 0, "series": 0,
                    "report_md": str(folder / "report.md"), "summary": rep}
        summ = rf.read_json(folder / "summary.json")
        if isinstance(summ, dict) and summ.get("study") in ("tune", "tune-actuator"):  # a `supercav tune` folder
            # its stores are the folders under it (train/, validation/*, actuator/): one report of them all
            return {"study": "tune", "folder": str(folder), "manifest_hash": None, "rows": 0, "series": 0,
                    "summary": summ}
        if (folder.parent / rf.MANIFEST).is_file() and (folder / "summary.json").is_file():
            raise ValueError(f"{folder}: one run of the study in {folder.parent}; run supercav report {folder.parent}")
        raise ValueError(f"{folder}: not a study folder (no {rf.MANIFEST}, no report.json of supercav reproduce)")
    st = read_study(folder)
    summ = rf.read_json(folder / "summary.json")
    if not isinstance(summ, dict):
        summ = {}
    study = st.manifest.get("config", {}).get("study")
    e = entry(study)
    recomputed = e.summary(folder, st, summ) if e.summary is not None else None
    if recomputed is not None:
        summ = recomputed
    elif not summ and st.rows:
        summ = {"rows": list(st.rows.values())}
    elif not summ:
        raise ValueError(f"{folder}: the {study} study holds no result yet (no summary.json, no rows)")
    # the wall times of the study's record are current (a summary.json may predate an interrupted call)
    summ = summ | study_wall_time(folder)
    return {"study": study, "folder": str(folder), "manifest_hash": st.manifest.get("hash"),
            "rows": len(st.rows), "series": len(st.series_ids), "summary": summ, "verified": st.verified,
            "problems": st.problems}
