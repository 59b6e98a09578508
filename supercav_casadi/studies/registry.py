"""The registry of the studies: for each study name (the ``study`` of its manifest), what
``supercav report DIR`` recomputes from its folder, the text it shows, the figures the study
draws, the predicate of a failed run or case and, for a study with a command of its own, the
command's name, help and options.

``supercav report`` (:func:`.summary.study_summary`), its text (:func:`report_text`) and the
command line's parser read this table instead of testing the name; a new study is its module,
its figures and one entry.

The functions an entry names may be given as ``"module:function"`` and are imported when first
read: the parser reads this table at every start of ``supercav``, which must not pay for
importing the studies (and CasADi) to show its help or refuse a bad flag.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from .store import Study

__all__ = ["StudyEntry", "STUDIES", "entry", "report_text", "resolve", "study_commands"]


def resolve(ref):
    """A callable given as itself or as ``"module:function"`` (imported here); None stays None."""
    if ref is None or callable(ref):
        return ref
    module, _, name = str(ref).partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"study registry: {ref!r} names no function ({type(exc).__name__}: {exc})") from None


class _Ref:
    """A field of :class:`StudyEntry` holding a callable or its ``"module:function"``, resolved
    (and then kept) the first time it is read."""

    def __set_name__(self, owner, name):
        self.slot = "_" + name

    def __get__(self, obj, objtype=None):
        if obj is None:  # the dataclass asks for the field's default
            return None
        ref = getattr(obj, self.slot)
        fn = resolve(ref)
        if fn is not ref:
            object.__setattr__(obj, self.slot, fn)
        return fn

    def __set__(self, obj, value):
        object.__setattr__(obj, self.slot, value)


@dataclass(frozen=True, eq=False, repr=False)  # eq, repr would import every function named
class StudyEntry:
    """One study as the commands that read its folder, and the parser, see it.

    Attributes
    ----------
    name : str, the study's name in its manifest (``config.study``)
    summary : callable, ``"module:function"`` or None, ``summary(folder, study, summ) -> dict or
        None``: the summary recomputed from the store (``study``: :class:`.store.Study`; ``summ``:
        its ``summary.json``, {} when absent); None (or a None result): the summary as written
    text : callable, ``"module:function"`` or None, ``text(report) -> str or None``: the lines of
        ``supercav report`` from :func:`.summary.study_summary`'s dict; None (or a None result):
        the summary's numbers, flattened (:func:`.texts.generic_report_text`)
    figures : tuple of str, the plotting functions the study draws its figures with
        (``module:function``), named so that the registry needs no matplotlib
    failed : callable, ``"module:function"`` or None, ``failed(row) -> bool``: a run or case the
        ``failed`` series policy keeps (:mod:`.store`); None: the study has no such runs
    failed_means : str, what ``failed`` counts, in words, for ``--keep-series`` help ("" when
        the study has no ``failed`` policy)
    command : str or None, the ``supercav`` command that runs the study; None: none of its own
        (``circle``, ``disturbed-circle``: ``supercav simulate``)
    help : str, the command's one-line help
    options : callable, str or None, the function (or its ``"module:function"``) adding the command's options to its argparse
        parser, ``options(p)``; None: ``_opts_<command>`` of ``cli/options_studies.py``
    run : callable, str or None, the function (or its ``"module:function"``) running the command, ``run(args) -> exit status``;
        None: ``cmd_<command>`` of ``cli/commands.py``
    columns : str, dict or None, the columns of the study's rows (name, unit, description: a dict
        ``{name: row_units.Column}`` or an iterable of ``Column``, or its ``"module:NAME"``), which
        :func:`.reader.read_study` and ``supercav export`` need; None: the study's table in
        :data:`.row_units.STUDY_COLUMNS`
    redraw : callable, str or None, ``redraw(data, out) -> [paths]``: the study's figures drawn
        again from its folder (``supercav plot``; ``data``: :class:`.reader.StudyData`); None: the
        study's function in :data:`.redraw.REDRAW`
    """

    name: str
    summary: Callable[[Path, "Study", dict], dict | None] | str | None = _Ref()
    text: Callable[[dict], str | None] | str | None = _Ref()
    figures: tuple[str, ...] = ()
    failed: Callable[[dict], bool] | str | None = _Ref()
    failed_means: str = ""
    command: str | None = None
    help: str = ""
    options: Callable | str | None = None
    run: Callable | str | None = None
    columns: object = None
    redraw: Callable | str | None = _Ref()

    def __repr__(self):
        return f"StudyEntry({self.name!r}, command={self.command!r})"


def _kept(st: "Study", runs: int) -> list:
    return sorted(i for i in st.series_ids if i in range(runs))


def _montecarlo_summary(folder: Path, st: "Study", summ: dict) -> dict:
    # deferred: the registry is read at every start of `supercav`; the studies import CasADi
    from .montecarlo import montecarlo_stats

    runs = int(summ.get("runs_requested", len(st.rows)))
    ordered = [st.rows[i] for i in range(runs) if i in st.rows]
    return summ | montecarlo_stats(ordered, runs) | {"kept_series": _kept(st, runs)}


def _robustness_summary(folder: Path, st: "Study", summ: dict) -> dict:
    # deferred: the registry is read at every start of `supercav`; the studies import CasADi
    from .robustness_report import stored_report

    runs = int(st.manifest.get("config", {}).get("runs", len(st.rows)))
    return summ | stored_report(st) | {"complete": all(i in st.rows for i in range(runs)),
                                       "kept_series": _kept(st, runs)}


def _sweep_summary(folder: Path, st: "Study", summ: dict) -> dict | None:
    # deferred: the registry is read at every start of `supercav`; the studies import CasADi
    from . import runfolder as rf
    from .engine import STORE_LAYOUT
    from .sweep import read_sweep

    if st.manifest.get("config", {}).get("layout") == STORE_LAYOUT:
        return summ | {k: v for k, v in read_sweep(folder, series=False).items() if k not in ("results", "pid")}
    if not summ and isinstance(rf.read_json(folder / "sweep.json"), list):
        return {"rows": rf.read_json(folder / "sweep.json")}  # a sweep folder of the older per-case layout
    return None


def _envelope_summary(folder: Path, st: "Study", summ: dict) -> dict | None:
    # deferred: the registry is read at every start of `supercav`; the studies import CasADi
    from .envelope import envelope_order

    if not st.rows:
        return None
    # the store holds the points in the order they arrived; listed in the axes' order
    return summ | {"rows": [st.rows[i] for i in envelope_order(st.rows)]}


_P = "supercav_casadi.plotting."
_S = "supercav_casadi.studies."
_T = _S + "texts:"

#: Every study, by the name its manifest (or, for ``reproduce``, its folder) gives it; the studies
#: with a command are offered by ``supercav --help`` in this order, after the other commands.
STUDIES: dict[str, StudyEntry] = {e.name: e for e in (
    StudyEntry("circle", figures=(_P + "sim:plot_run",)),
    StudyEntry("disturbed-circle", figures=(_P + "sim:plot_run", _P + "sim:plot_comparison")),
    StudyEntry("envelope", _envelope_summary, _T + "envelope_report_text", (_P + "envelope:plot_envelope",),
               command="envelope", help="max yaw rate vs fin limit, speed and cavitation number (CSV, PNG)"),
    StudyEntry("sweep", _sweep_summary, _T + "sweep_report_text", (_P + "sim:plot_sweep",),
               _S + "sweep:sweep_failed", "an error, stopped, planing or an allocation failure",
               command="sweep", help="Section 4.1: steady turns at several yaw rates, and the PID comparison"),
    StudyEntry("montecarlo", _montecarlo_summary, _T + "montecarlo_report_text", (_P + "sim:plot_montecarlo",),
               _S + "montecarlo:montecarlo_failed", "stopped (left the model's validity), planing or an "
               "allocation failure", command="montecarlo",
               help="Section 4.3: path following, D_q1 and yaw-rate noise, many seeds"),
    StudyEntry("robustness", _robustness_summary, _T + "robustness_report_text",
               (_P + "robustness:plot_robustness",), _S + "robustness:robustness_failed",
               "did not pass the criteria, whatever the reason (cross-track above the limit alone counts)",
               command="robustness",
               help="Monte Carlo over parameter uncertainty and seeds: success probability, what drives failures"),
    StudyEntry("tune", _S + "tune_report:train_summary", figures=(_P + "tune:plot_tune", _P + "tune:plot_actuator"),
               command="tune",
               help="robust design: CMA-ES over a training sample, held-out validation, the smallest rudder",
               options="supercav_casadi.cli.options_tune:opts_tune", run="supercav_casadi.cli.options_tune:cmd_tune",
               text="supercav_casadi.cli.options_tune:tune_report_text"),
    StudyEntry("tune-validation", _S + "tune_report:validation_summary", _S + "tune_report:validation_report_text"),
    StudyEntry("tune-actuator", _S + "tune_report:actuator_summary", "supercav_casadi.cli.options_tune:tune_report_text"),
    StudyEntry("reproduce", text=_T + "reproduce_report_text",
               failed_means="the Monte Carlo's: stopped, planing or an allocation failure",
               command="reproduce", help="all studies into one folder with a table of ours beside the paper's"),
)}


def entry(name) -> StudyEntry:
    """The registry entry of a study name; a name not registered (a study of another version,
    a manifest made by hand) gets an entry without summary, text or figures."""
    return STUDIES.get(name) or StudyEntry(str(name))


def study_commands() -> list[StudyEntry]:
    """The entries with a ``supercav`` command, in the table's order."""
    return [e for e in STUDIES.values() if e.command]


def report_text(d: dict) -> str:
    """``supercav report``: the study, its store and its summary (:func:`.summary.study_summary`),
    in its entry's words, else its summary's numbers."""
    # deferred: the registry is read at every start of `supercav`; the studies import CasADi
    from . import texts

    e = entry(d["study"])
    out = e.text(d) if e.text is not None else None
    return out if out is not None else texts.generic_report_text(d)
