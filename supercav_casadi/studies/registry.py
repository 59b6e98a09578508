"""The registry of the studies: for each study name (the ``study`` of its manifest), what
``supercav report DIR`` recomputes from its folder, the text it shows, the figures the study
draws and the predicate of a failed run or case.

``supercav report`` (:func:`.summary.study_summary`) and its text (:func:`report_text`) read
this table instead of testing the name; a new study is its module, its figures and one entry.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from . import runfolder as rf
from . import texts
from .engine import STORE_LAYOUT
from .envelope import envelope_order
from .montecarlo import montecarlo_failed, montecarlo_stats
from .robustness import robustness_failed
from .robustness_report import stored_report
from .store import Study
from .sweep import read_sweep, sweep_failed

__all__ = ["StudyEntry", "STUDIES", "entry", "report_text"]


@dataclass(frozen=True)
class StudyEntry:
    """One study as the commands that read its folder see it.

    Attributes
    ----------
    name : str, the study's name in its manifest (``config.study``)
    summary : callable or None, ``summary(folder, study, summ) -> dict or None``: the summary
        recomputed from the store (``study``: :class:`.store.Study`; ``summ``: its
        ``summary.json``, {} when absent); None (or a None result): the summary as written
    text : callable or None, ``text(report) -> str or None``: the lines of ``supercav report``
        from :func:`.summary.study_summary`'s dict; None (or a None result): the summary's
        numbers, flattened (:func:`.texts.generic_report_text`)
    figures : tuple of str, the plotting functions the study draws its figures with
        (``module:function``), named so that the registry needs no matplotlib
    failed : callable or None, ``failed(row) -> bool``: a run or case the ``failed`` series
        policy keeps (:mod:`.store`); None: the study has no such runs
    """

    name: str
    summary: Callable[[Path, Study, dict], dict | None] | None = None
    text: Callable[[dict], str | None] | None = None
    figures: tuple[str, ...] = ()
    failed: Callable[[dict], bool] | None = None


def _kept(st: Study, runs: int) -> list:
    return sorted(i for i in st.series_ids if i in range(runs))


def _montecarlo_summary(folder: Path, st: Study, summ: dict) -> dict:
    runs = int(summ.get("runs_requested", len(st.rows)))
    ordered = [st.rows[i] for i in range(runs) if i in st.rows]
    return summ | montecarlo_stats(ordered, runs) | {"kept_series": _kept(st, runs)}


def _robustness_summary(folder: Path, st: Study, summ: dict) -> dict:
    runs = int(st.manifest.get("config", {}).get("runs", len(st.rows)))
    return summ | stored_report(st) | {"complete": all(i in st.rows for i in range(runs)),
                                       "kept_series": _kept(st, runs)}


def _sweep_summary(folder: Path, st: Study, summ: dict) -> dict | None:
    if st.manifest.get("config", {}).get("layout") == STORE_LAYOUT:
        return summ | {k: v for k, v in read_sweep(folder, series=False).items() if k not in ("results", "pid")}
    if not summ and isinstance(rf.read_json(folder / "sweep.json"), list):
        return {"rows": rf.read_json(folder / "sweep.json")}  # a sweep folder of the older per-case layout
    return None


def _envelope_summary(folder: Path, st: Study, summ: dict) -> dict | None:
    if not st.rows:
        return None
    # the store holds the points in the order they arrived; listed in the axes' order
    return summ | {"rows": [st.rows[i] for i in envelope_order(st.rows)]}


#: Every study, by the name its manifest (or, for ``reproduce``, its folder) gives it.
STUDIES: dict[str, StudyEntry] = {e.name: e for e in (
    StudyEntry("circle", figures=("supercav_casadi.plotting.sim:plot_run",)),
    StudyEntry("disturbed-circle", figures=("supercav_casadi.plotting.sim:plot_run",
                                            "supercav_casadi.plotting.sim:plot_comparison")),
    StudyEntry("sweep", _sweep_summary, texts.sweep_report_text, ("supercav_casadi.plotting.sim:plot_sweep",),
               sweep_failed),
    StudyEntry("montecarlo", _montecarlo_summary, texts.montecarlo_report_text,
               ("supercav_casadi.plotting.sim:plot_montecarlo",), montecarlo_failed),
    StudyEntry("robustness", _robustness_summary, texts.robustness_report_text,
               ("supercav_casadi.plotting.robustness:plot_robustness",), robustness_failed),
    StudyEntry("envelope", _envelope_summary, texts.envelope_report_text,
               ("supercav_casadi.plotting.envelope:plot_envelope",)),
    StudyEntry("reproduce", text=texts.reproduce_report_text),
)}


def entry(name) -> StudyEntry:
    """The registry entry of a study name; a name not registered (a study of another version,
    a manifest made by hand) gets an entry without summary, text or figures."""
    return STUDIES.get(name) or StudyEntry(str(name))


def report_text(d: dict) -> str:
    """``supercav report``: the study, its store and its summary (:func:`.summary.study_summary`),
    in its entry's words, else its summary's numbers."""
    e = entry(d["study"])
    out = e.text(d) if e.text is not None else None
    return out if out is not None else texts.generic_report_text(d)
