"""``supercav robustness``: a Monte Carlo over parameter uncertainty and seeds.

What a study is:

* an uncertainty file (``models/uncertainty/*.toml``, :func:`load_uncertainty`):
  one distribution per free parameter (:data:`~supercav_casadi.theta.FREE_PARAMETERS`)
  with its bounds and where the range comes from, and the pass/fail criteria;
* ``runs`` samples of it (:func:`sample`: a seeded Latin hypercube or plain
  random), run ``i`` with the noise seed ``seed + i``;
* one maneuver (the Section 4.3 path, a circle at a yaw rate, the disturbed circle);
* model mismatch by default: the plant flies the sampled vehicle, the controller
  and the allocation use the nominal (design) vehicle except for the deflection
  limits (known hardware) (:meth:`ClosedLoop.controller_theta`); with
  ``known=True`` the controller knows the vehicle.

One compiled closed loop (free parameters = the file's, ``mismatch=True``)
serves every run; a worker builds it once and runs many samples
(:class:`RobustnessWorker`, :func:`robustness_run`).

The study folder is a compact study store (:mod:`.store`, as the Monte Carlo's):
``manifest.json`` (configuration and hash: the uncertainty file by content and
its distributions, runs, seed, sampler, maneuver, criteria, mismatch),
``rows.jsonl`` (one flat row per finished run, :func:`store_row`, appended and
fsynced as each run finishes: a killed study loses only the runs in flight; a
resume drops a torn last line and never doubles a run), ``series/`` (the full
time series of the runs ``keep`` asks for within ``max_series``, default the first
and the 9 failed runs with the smallest ids: :class:`.store.SeriesPlan`),
``summary.json`` (:func:`report`; ``supercav report DIR`` recomputes it from the
rows, :func:`stored_report`), ``report.md`` (the verdict under the file's and the strict
criteria, :func:`.criteria.report_markdown`) and the figures (:mod:`supercav_casadi.plotting.robustness`).
The runs go through :func:`.batch.run_batch` (:class:`RobustnessMaker`): local
processes, a Dask LocalCluster (``local:N``) or a Dask cluster.

The criteria, their reasons and the verdict under the study's and the strict
criteria are in :mod:`.criteria`; the statistics (without scipy) in :mod:`.stats`.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..inputs import show
from ..allocation.trim import default_disturbed_yaw_rate
from ..params import PHYSICAL_RANGES, data_file
from ..schema import Key, Schema, SchemaError, Table, check, check_table, file_label, read_toml
from ..theta import FREE_PARAMETERS
from .criteria import STRICT, Criteria, evaluate, load_criteria, report_markdown, verdict
from .stats import (Z95, binned_failure_rates, clopper_pearson_interval, rankdata,  # noqa: F401 (re-exported)
                    spearman, wilson_interval)
from .store import MAX_SERIES

__all__ = [
    "Distribution", "Criteria", "Uncertainty", "load_uncertainty", "default_uncertainty_path",
    "lhs_unit", "random_unit", "sample", "norm_cdf", "norm_ppf",
    "wilson_interval", "clopper_pearson_interval", "rankdata", "spearman", "binned_failure_rates",
    "evaluate", "robustness_run", "RobustnessWorker", "RobustnessMaker", "robustness", "read_robustness", "report",
    "stored_report", "store_row", "unstore_row",
    "robustness_scenario", "METRICS", "WORST_METRIC", "WORST_RANKING", "MANEUVERS", "check_fuel", "no_effect",
]

Progress = Callable[[str], None] | None

#: The unit each free parameter has in an uncertainty file, and its factor to SI.
FILE_UNITS: dict[str, tuple[str, float]] = {
    "m0": ("kg", 1.0), "sigma": ("1", 1.0), "C_x0": ("1", 1.0),
    "delta_psi_max": ("deg", math.pi / 180), "delta_theta_max": ("deg", math.pi / 180),
    "delta_r_max": ("deg", math.pi / 180), "delta_e_max": ("deg", math.pi / 180),
    "delta_f_max": ("deg", math.pi / 180),
    "dist_amplitude": ("1", 1.0), "noise_q": ("deg/s", math.pi / 180),
}

#: Physical range of each entry in the file's unit: the parameter file's
#: (:data:`~supercav_casadi.params.PHYSICAL_RANGES`) for vehicle entries.
RANGES: dict[str, tuple[float, float]] = {
    "m0": PHYSICAL_RANGES["vehicle.m0"], "sigma": PHYSICAL_RANGES["cavity.sigma"],
    "C_x0": PHYSICAL_RANGES["cavitator.C_x0"],
    "delta_psi_max": PHYSICAL_RANGES["limits.delta_psi_max"],
    "delta_theta_max": PHYSICAL_RANGES["limits.delta_theta_max"],
    "delta_r_max": PHYSICAL_RANGES["limits.delta_r_max"], "delta_e_max": PHYSICAL_RANGES["limits.delta_e_max"],
    "delta_f_max": PHYSICAL_RANGES["limits.delta_r_max"],
    "dist_amplitude": (1e-6, 100.0),  # a factor on the scenario's disturbance
    "noise_q": (0.0, 20.0),  # deg/s rms: a gyro worse than 20 deg/s is no gyro
}

_DIST_KEYS = {"uniform": ("low", "high"), "normal": ("mean", "std", "low", "high"),
              "triangular": ("low", "mode", "high")}
MANEUVERS = ("path", "circle", "disturbed-circle")

#: The per-run metrics of a row (from the run's summary), and the one the drivers are ranked on.
METRICS = ("max_cross_track_m", "rmse_cross_track_m", "max_abs_roll_rate_deg_s", "max_abs_sway_m_s",
           "planing_time_fraction", "max_planing_force_N", "allocation_failures", "max_allocation_residual",
           "final_yaw_rate_deg_s", "saturated_steps", "saturation_episodes", "longest_saturation_s",
           "saturation_time_s")
#: Counts among the metrics, stored as integers; a summary key copied into the row when present.
_COUNTS = ("allocation_failures", "saturated_steps", "saturation_episodes")
_OPTIONAL_METRICS = ("estimator_collapses",)
WORST_METRIC = "max_cross_track_m"
#: How the drivers' ``spearman_worst`` ranks a run that did not finish.
WORST_RANKING = ("a run stopped early (left the model's validity) or refused ranks worst (+inf): "
                 "worse than any run that finished")
DRIVER_BINS = 5  # equal-count bins of the binned failure rates


# ====================================================================== the uncertainty file
@dataclass(frozen=True)
class Distribution:
    """One uncertain parameter (values in the file's unit, :data:`FILE_UNITS`).

    Attributes
    ----------
    name : str, a :data:`~supercav_casadi.theta.FREE_PARAMETERS` name
    kind : "uniform", "normal" (truncated to [low, high]) or "triangular"
    low, high : float, the bounds (every sample lies in [low, high])
    mean, std : float, the normal's (before truncation); NaN otherwise
    mode : float, the triangular's; NaN otherwise
    unit : str, the file's unit
    source : str, where the range comes from
    """

    name: str
    kind: str
    low: float
    high: float
    unit: str
    source: str
    mean: float = math.nan
    std: float = math.nan
    mode: float = math.nan

    def ppf(self, u) -> np.ndarray:
        """The inverse CDF at u in [0, 1) (file units)."""
        u = np.asarray(u, float)
        a, b = self.low, self.high
        if self.kind == "uniform":
            return a + u * (b - a)
        if self.kind == "triangular":
            c = self.mode
            fc = (c - a) / (b - a)
            left = a + np.sqrt(u * (b - a) * (c - a))
            right = b - np.sqrt((1.0 - u) * (b - a) * (b - c))
            return np.where(u < fc, left, right)
        lo, hi = norm_cdf((a - self.mean) / self.std), norm_cdf((b - self.mean) / self.std)
        x = self.mean + self.std * norm_ppf(lo + u * (hi - lo))
        return np.clip(x, a, b)  # round-off at the tails

    def to_si(self, v: float) -> float:
        return float(v) * FILE_UNITS[self.name][1]


@dataclass(frozen=True)
class Uncertainty:
    """An uncertainty file: its distributions (in file order) and criteria."""

    name: str
    description: str
    parameters: tuple[Distribution, ...]
    criteria: Criteria
    source: str = ""
    digest: str = field(default="", compare=False)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.parameters)

    def theta(self, row) -> dict:
        """``{name: SI value}`` of one sample (file units, in :attr:`names` order)."""
        return {d.name: d.to_si(v) for d, v in zip(self.parameters, row)}


def default_uncertainty_path() -> Path:
    """``models/uncertainty/yang2023.toml``, shipped with the package."""
    return data_file("uncertainty", "yang2023.toml")


#: The uncertainty file's top level; ``[criteria]`` (:func:`.criteria.load_criteria`) and
#: ``[parameters.<name>]`` (:func:`_distribution`) are checked by the loader.
SCHEMA = Schema("uncertainty file", (
    Table("", (Key("name", "string", "the study's name", nonempty=True),
               Key("description", "string", "what is uncertain"))),
), extra=("criteria", "parameters"))
_DIST_DOC = {"low": "lower bound", "high": "upper bound", "mean": "the normal's mean (before truncation)",
             "std": "the normal's standard deviation", "mode": "the triangular's mode"}


def _dist_table(label: str, name: str, kind: str) -> Table:
    """The table ``[parameters.<name>]`` of a ``kind`` distribution, in the parameter's file unit."""
    unit = FILE_UNITS[name][0]
    num = {k: Key(k, "number", _DIST_DOC[k], unit=unit, range=RANGES[name] if k in ("low", "high") else None,
                  gt=0.0 if k == "std" else None) for k in _DIST_KEYS[kind]}
    return Table(label, (Key("distribution", "choice", "the distribution", choices=tuple(_DIST_KEYS)),
                         *num.values(), Key("unit", "string", f"the parameter's unit, {unit!r}"),
                         Key("source", "string", "where the range comes from", nonempty=True)))


def _distribution(file: str, name: str, entry) -> Distribution:
    label = f"parameters.{name}"
    if name not in FREE_PARAMETERS:
        raise SchemaError(file, label, "", "unknown parameter; [parameters] takes "
                                           f"{', '.join(sorted(FREE_PARAMETERS))}")
    if not isinstance(entry, dict):
        raise SchemaError(file, label, "", f"must be a table, got {show(entry, 60)}")
    kind = entry.get("distribution")
    if kind not in _DIST_KEYS:
        raise SchemaError(file, label, "distribution", f"must be one of {sorted(_DIST_KEYS)}, got {show(kind, 60)}")
    unit = FILE_UNITS[name][0]
    if "unit" in entry and entry["unit"] != unit:
        raise SchemaError(file, label, "unit", f"{show(entry['unit'], 40)} is not the expected {unit!r}")
    vals = check_table(_dist_table(label, name, kind), entry, file)
    lo, hi = vals["low"], vals["high"]
    if not lo < hi:
        raise SchemaError(file, label, "low", f"must be below high = {hi:g}, got {lo:g}")
    for k in ("mode", "mean"):
        if k in vals and not lo <= vals[k] <= hi:
            raise SchemaError(file, label, k, f"must lie in [low, high] = [{lo:g}, {hi:g}], got {vals[k]:g}")
    return Distribution(name, kind, lo, hi, unit, vals["source"], **{k: v for k, v in vals.items()
                                                                    if k in ("mean", "std", "mode")})


def load_uncertainty(path: str | Path | None = None, params=None) -> Uncertainty:
    """Read an uncertainty file (default :func:`default_uncertainty_path`); the
    corners are checked on ``params`` (default the nominal vehicle file).

    Refused in one line naming the file, the table and the key
    (:class:`~supercav_casadi.schema.SchemaError`): an unknown top-level key, parameter or entry key; a
    missing one; a wrong unit; a bound outside the parameter's physical range
    (:data:`RANGES`); low >= high, a mode or mean outside the bounds, std <= 0;
    two entries that set the same vehicle parameter (``delta_f_max`` with a
    fin limit); a vehicle at a corner of the ranges where the model does not
    hold (a sigma whose cavity is shorter than the body).
    """
    import hashlib

    from ..model import model_validity
    from ..params import load_params
    from ..theta import params_with, theta_layout

    path = Path(path) if path is not None else default_uncertainty_path()
    data, raw = read_toml(path, "uncertainty file")
    file = file_label(path)
    top = check(SCHEMA, data, file)[""]
    for name in ("criteria", "parameters"):
        if name not in data:
            raise SchemaError(file, name, "", "missing table")
    if not isinstance(data["parameters"], dict) or not data["parameters"]:
        raise SchemaError(file, "parameters", "", "must hold at least one parameter table")
    dists = tuple(_distribution(file, n, e) for n, e in data["parameters"].items())
    try:
        theta_layout([d.name for d in dists])
    except ValueError as exc:
        raise SchemaError(file, "parameters", "", str(exc)) from None
    nominal = params if params is not None else load_params()
    for d in dists:
        if FREE_PARAMETERS[d.name].where == "scenario":
            continue
        for k, v in (("low", d.low), ("high", d.high)):
            try:
                model_validity(params_with(nominal, **{d.name: d.to_si(v)}))
            except ValueError as exc:
                raise SchemaError(file, f"parameters.{d.name}", k, f"the model does not hold at {v:g} {d.unit} "
                                  f"({exc})") from None
    return Uncertainty(top["name"], top["description"], dists, load_criteria(path, data["criteria"]),
                       source=str(path), digest=hashlib.sha256(raw).hexdigest())


# ====================================================================== sampling
def lhs_unit(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """Latin hypercube in [0, 1)^d: in every dimension exactly one of the n samples
    in each stratum [k/n, (k+1)/n), placed uniformly inside it, strata paired at random."""
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def random_unit(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """Plain random samples in [0, 1)^d."""
    return rng.random((n, d))


def sample(unc: Uncertainty, n: int, seed: int = 0, sampler: str = "lhs") -> np.ndarray:
    """``n`` samples (n, len(unc.names)) of the file's distributions, file units.
    The same seed gives the same samples."""
    if sampler not in ("lhs", "random"):
        raise ValueError(f"sampler must be 'lhs' or 'random', got {sampler!r}")
    rng = np.random.default_rng(seed)
    d = len(unc.parameters)
    u = lhs_unit(n, d, rng) if sampler == "lhs" else random_unit(n, d, rng)
    return np.column_stack([dist.ppf(u[:, j]) for j, dist in enumerate(unc.parameters)]) if d else u


def norm_cdf(x) -> np.ndarray:
    """Standard normal CDF."""
    x = np.asarray(x, float)
    return 0.5 * (1.0 + np.vectorize(math.erf)(x / math.sqrt(2.0)))


def norm_ppf(p) -> np.ndarray:
    """Standard normal quantile: Acklam's rational approximation (relative error
    1.2e-9) refined by two Newton steps on :func:`norm_cdf` (then to round-off)."""
    p = np.asarray(p, float)
    a = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02, 1.383577518672690e+02,
         -3.066479806614716e+01, 2.506628277459239e+00)
    b = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02, 6.680131188771972e+01,
         -1.328068155288572e+01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00, -2.549732539343734e+00,
         4.374664141464968e+00, 2.938163982698783e+00)
    dd = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00)
    pc = np.clip(p, 1e-300, 1 - 1e-16)
    q = np.where(pc < 0.5, pc, 1.0 - pc)
    tail = q < 0.02425
    r = np.sqrt(-2.0 * np.log(np.where(tail, q, 0.5)))
    xt = (((((c[0] * r + c[1]) * r + c[2]) * r + c[3]) * r + c[4]) * r + c[5]) / \
        ((((dd[0] * r + dd[1]) * r + dd[2]) * r + dd[3]) * r + 1.0)
    s = q - 0.5
    t = s * s
    xc = (((((a[0] * t + a[1]) * t + a[2]) * t + a[3]) * t + a[4]) * t + a[5]) * s / \
        (((((b[0] * t + b[1]) * t + b[2]) * t + b[3]) * t + b[4]) * t + 1.0)
    x = np.where(tail, xt, xc)  # x is the quantile of q (<= 0.5): negative
    x = np.where(pc < 0.5, x, -x)
    for _ in range(2):
        x = x - (norm_cdf(x) - pc) * math.sqrt(2 * math.pi) * np.exp(0.5 * x * x)
    return np.where(p <= 0, -np.inf, np.where(p >= 1, np.inf, x))


# ====================================================================== one run
def _robustness_run(model, scenario, closed_loop, runner, unc: Uncertainty, criteria: Criteria, i: int,
                    seed: int, values, known: bool = False):
    """:func:`robustness_run` and the run's :class:`SimResult` (None when the run raised)."""
    from ..simulation.runner import simulate

    cl = closed_loop
    values = [float(v) for v in values]
    sc = scenario.with_(seed=int(seed))
    row = {"run": int(i), "seed": int(seed), "params": dict(zip(unc.names, values))}
    t0 = time.perf_counter()
    try:
        th = cl.theta_for(unc.theta(values), sc)
        res = simulate(model, sc, theta=th, theta_ctrl=cl.controller_theta(th, known=known),
                       closed_loop=cl, runner=runner)
    except (ValueError, RuntimeError) as exc:  # one bad sample never ends the study
        row.update({m: None for m in METRICS})  # JSON null: no number
        row.update(stopped="", error=str(exc).splitlines()[0][:300], passed=False,
                   reasons=["error"], wall_time_s=time.perf_counter() - t0)
        return row, None
    s = res.summary
    row.update({m: (float(s[m]) if s.get(m) is not None else math.nan) for m in METRICS})
    row.update({m: int(s[m]) for m in _COUNTS})
    row.update({m: s[m] for m in _OPTIONAL_METRICS if s.get(m) is not None})
    row["sim_time_s"] = float(s["sim_time_s"])
    row["stopped"] = s["stopped"]
    row["error"] = ""
    ok, why = evaluate(row, criteria)  # the row carries what any criteria need (criteria.ROW_KEYS)
    row.update(passed=ok, reasons=why, wall_time_s=time.perf_counter() - t0)
    return row, res


def robustness_run(model, scenario, closed_loop, runner, unc: Uncertainty, criteria: Criteria, i: int,
                   seed: int, values, known: bool = False) -> dict:
    """One run of a robustness study: the row it writes.

    ``values``: the sample (file units, ``unc.names`` order); ``seed``: the noise
    seed; ``closed_loop`` and ``runner``: the study's loop (free = ``unc.names``,
    ``mismatch=True``) and its compiled runner, made once per worker. Pure: the
    row depends on its inputs only (but ``wall_time_s``).
    """
    return _robustness_run(model, scenario, closed_loop, runner, unc, criteria, i, seed, values, known)[0]


class RobustnessWorker:
    """The closed loop and compiled runner of a study made once, many runs (:meth:`one`)."""

    def __init__(self, model, scenario, unc: Uncertainty, criteria: Criteria, known: bool, build_dir=None,
                 chunk: int = 1000, progress=None):
        from ..simulation.closed_loop import ClosedLoop
        from ..simulation.runner import FastRunner

        self.model, self.scenario, self.unc, self.criteria, self.known = model, scenario, unc, criteria, known
        self.cl = ClosedLoop(model, scenario, free=unc.names, mismatch=True)
        self.runner = FastRunner(self.cl, chunk=min(chunk, scenario.n_steps), compiled=True, build_dir=build_dir,
                                 progress=progress)

    def one(self, i, seed, values) -> dict:
        return self.one_with_result(i, seed, values)[0]

    def one_with_result(self, i, seed, values):
        return _robustness_run(self.model, self.scenario, self.cl, self.runner, self.unc, self.criteria, i, seed,
                               values, self.known)


class RobustnessMaker:
    """``make_worker`` of a robustness study (:func:`.batch.run_batch`): picklable, one loop per process.

    The vehicle travels as its parameters and effect switches (rebuilt on the
    worker), the compiled loop as a :class:`.batch.LibraryBlob` on Dask; a
    forked local worker inherits the parent's :class:`RobustnessWorker`
    (``prebuilt``, never pickled). A task is ``(run, seed, sample)`` or
    ``(run, seed, sample, series)``, ``series`` what the study asks of the
    run's series (:data:`.store.SERIES_YES`, ``SERIES_NO``, ``SERIES_IF_FAILED``:
    failed = did not pass; without it the unbounded policy ``keep``, run 0 the
    first); the result ``(stored row, series or None)`` (:func:`store_row`): a
    series the client will not keep is never sent.
    """

    def __init__(self, model, scenario, unc, criteria, known, build_dir=None, library=None,
                 keep="first,failed", prebuilt=None):
        self.params, self.effects = model.params, model.effects
        self.scenario, self.unc, self.criteria, self.known = scenario, unc, criteria, known
        self.build_dir, self.library, self.keep, self.prebuilt = build_dir, library, keep, prebuilt

    def __getstate__(self):
        return self.__dict__ | {"prebuilt": None}

    def __call__(self):
        from ..model import VehicleModel
        from .runfolder import run_arrays
        from .store import keep_series, wants_series

        w = self.prebuilt
        if w is None:
            build_dir = self.build_dir
            if self.library is not None:
                build_dir = self.library.install().parent  # into this worker's own cache: no compiler needed
            model = VehicleModel.build(self.params, self.effects)
            w = RobustnessWorker(model, self.scenario, self.unc, self.criteria, self.known, build_dir)

        def one(task):
            i, seed, values, *mode = task
            row, res = w.one_with_result(i, seed, values)
            if mode:
                keep = res is not None and wants_series(mode[0], not row["passed"])
            else:
                keep = res is not None and keep_series(self.keep, first=(i == 0), failed=not row["passed"])
            return store_row(row), (run_arrays(res) if keep else None)
        return one


# ====================================================================== the study
def store_row(row: dict) -> dict:
    """A run's row as the study store holds it: flat (``params.m0``), the reasons one JSON string."""
    from .store import flatten

    return flatten(row | {"reasons": json.dumps(row["reasons"])})


def unstore_row(flat: dict) -> dict:
    """The row of :func:`robustness_run` back from :func:`store_row`."""
    row, params = {}, {}
    for k, v in flat.items():
        if k.startswith("params."):
            params[k[len("params."):]] = v
        else:
            row[k] = v
    row["params"] = params
    row["reasons"] = json.loads(row["reasons"])
    return row


def robustness_scenario(model, base, maneuver: str = "path", yaw_rate_deg: float | None = None,
                        duration: float | None = None, controller: str | None = None):
    """The scenario of a maneuver: ``path`` (Section 4.3: LOS, D_q1, 0.25 deg/s noise),
    ``circle`` (a steady turn, default 30 deg/s, no disturbance) or ``disturbed-circle``
    (Section 4.2's disturbance, default yaw rate :func:`~supercav_casadi.allocation.trim.default_disturbed_yaw_rate`);
    the controller (default :data:`~.presets.PATH_CONTROLLER`) flies every maneuver."""
    from . import presets

    base = base.with_(controller=controller or presets.PATH_CONTROLLER)
    if maneuver == "path":
        if yaw_rate_deg is not None:
            raise ValueError("--yaw-rate applies to the circle maneuvers, not to 'path'")
        return presets.montecarlo_scenario(base, model.params.V, duration=duration, controller=base.controller)
    if maneuver == "circle":
        return base.with_(yaw_rate=math.radians(30.0 if yaw_rate_deg is None else yaw_rate_deg),
                          duration=duration or presets.CIRCLE_DURATION_S)
    if maneuver == "disturbed-circle":
        w = default_disturbed_yaw_rate(model) if yaw_rate_deg is None else math.radians(yaw_rate_deg)
        return presets.disturbed_scenario(base, w, duration)
    raise ValueError(f"maneuver must be one of {MANEUVERS}, got {maneuver!r}")


def _stored(study, runs: int | None = None) -> list[dict]:
    """The rows of a :class:`.store.Study` (or store) in run order, as :func:`robustness_run` made them."""
    rows = study.rows if isinstance(study.rows, dict) else study.rows()
    ids = sorted(i for i in rows if isinstance(i, int) and (runs is None or 0 <= i < runs))
    return [unstore_row(rows[i]) for i in ids]


def read_robustness(out) -> dict:
    """A study folder read back (:func:`.store.read_study`): ``{"manifest", "rows" (in run order), "summary",
    "series_ids"}`` exactly as written."""
    from . import runfolder as rf
    from .store import read_study

    st = read_study(out)
    return {"manifest": st.manifest, "rows": _stored(st), "summary": rf.read_json(Path(out) / "summary.json"),
            "series_ids": list(st.series_ids)}


def _from_manifest(manifest: dict) -> tuple[Uncertainty, Criteria]:
    """The study's distributions and criteria as its manifest records them (for ``supercav report``)."""
    cfg = manifest["config"]
    num = ("low", "high", "mean", "std", "mode")  # NaN is stored as the string "nan" (runfolder.jsonable)
    dists = tuple(Distribution(**{k: float(v) if k in num else v for k, v in d.items()})
                  for d in cfg["uncertainty"]["distributions"])
    c = dict(cfg["criteria"])  # a manifest of before the sources and episodes has the four first keys only
    if isinstance(c.get("max_saturation_episode_s"), str):
        c["max_saturation_episode_s"] = float(c["max_saturation_episode_s"])  # "inf" as runfolder.jsonable wrote it
    criteria = Criteria(**c)
    return Uncertainty("", "", dists, criteria), criteria


def stored_report(study) -> dict:
    """:func:`report` recomputed from a :class:`.store.Study`'s rows and manifest (``supercav report DIR``)."""
    unc, criteria = _from_manifest(study.manifest)
    sc = study.manifest["config"].get("scenario") or {}
    inert = no_effect(unc.names, disturbance=sc.get("disturbance"))
    return report(_stored(study, study.manifest["config"].get("runs")), unc, criteria, inert)


def check_fuel(scenario, params, unc: Uncertainty, what: str = "duration") -> None:
    """Refuse a duration that outlasts the fuel of the lightest vehicle the study samples.

    :func:`~supercav_casadi.simulation.scenario.check_duration` checks the
    nominal mass; a sampled m0 below it empties earlier (m0 + mdot t = 0 at
    t = m0/|mdot|), and such a run would stop and be counted a validity
    failure. Every distribution's support is [low, high], so the lightest
    vehicle is m0 = low.
    """
    if "m0" not in unc.names or not params.mdot < 0.0:
        return
    low = next(d for d in unc.parameters if d.name == "m0").low
    t_empty = low / -params.mdot
    if scenario.duration >= t_empty:
        raise ValueError(f"{what} {scenario.duration:g} s outlasts the fuel of the lightest sampled vehicle: "
                         f"m0 = {low:g} kg (the uncertainty's low bound) empties at t = m0/|mdot| = "
                         f"{t_empty:.1f} s (the nominal {params.m0:g} kg at {params.m0 / -params.mdot:.1f} s)")


#: Why a free parameter has no effect in a maneuver (:func:`no_effect`).
NO_EFFECT_DISTURBANCE = "the maneuver has no disturbance for the factor to scale"


def no_effect(names, scenario=None, disturbance: str | None = None) -> dict[str, str]:
    """``{name: why}`` of the sampled parameters that cannot change a run of this maneuver.

    ``dist_amplitude`` scales the scenario's disturbance: with none (the
    ``circle`` maneuver) it multiplies zero. Such a parameter is still sampled
    (the samples stay those of the file, reproducible) but is left out of the
    drivers: its correlation with anything is noise. ``noise_q`` always acts,
    since the sample sets the noise level whatever the scenario's.
    """
    if disturbance is None and scenario is not None:
        disturbance = scenario.disturbance
    out = {}
    if "dist_amplitude" in names and disturbance == "none":
        out["dist_amplitude"] = NO_EFFECT_DISTURBANCE
    return out



def robustness(model, scenario, out, unc: Uncertainty | None = None, runs: int = 100, seed: int = 0,
               sampler: str = "lhs", known: bool = False, criteria: Criteria | None = None,
               workers: int | None = None, figures: bool = True, build_dir=None, progress: Progress = None,
               fresh: bool = False, maneuver: str = "path", scheduler: str | None = None,
               keep: str = "first,failed", max_series: int = MAX_SERIES) -> dict:
    """Run a robustness study into ``out`` and return its :func:`report` (also ``summary.json``).

    ``scenario``: the maneuver's (:func:`robustness_scenario`); ``criteria``
    default the file's. The folder is a :class:`.store.StudyStore` (a row per
    run, :func:`store_row`; the series ``keep`` asks for, at most ``max_series``
    (default :data:`.store.MAX_SERIES` = 10; 0: no bound) chosen by run id:
    :class:`.store.SeriesPlan`, failed = did not pass, the failed runs with the
    smallest ids, re-run for their series once every row is in). Size: about
    0.8 kB a row and 10 MB a kept series of the 21 s path: 10,000 runs with the
    default 10 series are about 110 MB (60 % of them fail: unbounded, 60 GB).
    The runs go through :func:`.batch.run_batch` (``workers`` local processes,
    or Dask with ``scheduler``). Resumable: finished runs are not redone; a
    folder made with other settings is refused (the manifest names what
    differs) unless ``fresh``. Ctrl-C raises :class:`.simstudies.StudyInterrupted`.
    """
    from ..simulation.scenario import check_duration
    from . import runfolder as rf
    from .batch import LibraryBlob, scheduler_label
    from .simstudies import STORE_LAYOUT, _say, run_into_store, study_config
    from .store import SERIES_YES, SeriesPlan, StudyStore

    unc = unc or load_uncertainty()
    criteria = criteria or unc.criteria
    check_duration(scenario, model.params)
    check_fuel(scenario, model.params, unc)  # the lightest sampled vehicle empties first
    plan = SeriesPlan(keep, max_series)  # a bad policy or bound is refused before any work
    samples = sample(unc, runs, seed, sampler)
    cfg = study_config(model, scenario.with_(seed=seed), maneuver=maneuver, runs=runs, sampler=sampler,
                       controller_knows_vehicle=bool(known), criteria=rf.jsonable(criteria),
                       uncertainty={"file_sha256": unc.digest, "parameters": list(unc.names),
                                    "distributions": rf.jsonable(list(unc.parameters))},
                       layout=STORE_LAYOUT)
    man = rf.manifest("robustness", cfg)
    man["files"] = {"model": str(model.params.source), "uncertainty": unc.source,
                    "path": str(scenario.path_file) if scenario.path_file else None}
    inert = no_effect(unc.names, scenario)
    for name, why in inert.items():
        _say(progress, f"robustness: {name} has no effect in this maneuver ({why}): sampled, not ranked as a driver")
    store = StudyStore.open(out, man, fresh=fresh, valid_id=range(runs).__contains__, progress=progress)
    out = store.folder
    try:
        def task(i, mode):
            return (i, seed + i, [float(v) for v in samples[i]], mode)

        todo = [(i, task(i, plan.phase1(i))) for i in range(runs) if i not in store.done_ids()]
        workers = max(1, workers or (os.cpu_count() or 1))

        def line(n, i, row, elapsed):
            if n == runs or n % max(1, runs // 50) == 0 or runs <= 50:
                return f"[{n}/{runs}] run {i}: {'pass' if row['passed'] else 'FAIL'} ({elapsed:.1f} s)"
            return None

        def make_worker():
            _say(progress, "robustness: building the closed loop")
            parent = RobustnessWorker(model, scenario, unc, criteria, known, build_dir, progress=progress)
            return RobustnessMaker(model, scenario, unc, criteria, known, build_dir=build_dir, keep=keep,
                                   library=LibraryBlob(parent.runner.library) if scheduler else None,
                                   prebuilt=None if scheduler else parent)

        walls = run_into_store(store, "robustness", runs, todo, make_worker, line, workers, scheduler, progress,
                              plan=plan, failed=lambda r: not r["passed"] and not r["error"],
                              series_task=lambda i: task(i, SERIES_YES))
        ordered = _stored(store, runs)
        kept = sorted(i for i in store.series_ids() if isinstance(i, int) and i < runs)
    finally:
        store.close()
    summ = report(ordered, unc, criteria, inert)
    summ.update(runs_requested=runs, complete=len(ordered) == runs, seed=seed, sampler=sampler,
                maneuver=maneuver, controller_knows_vehicle=bool(known), uncertainty=unc.source,
                workers=workers, scheduler=scheduler_label(scheduler), kept_series=kept, keep_series=keep, max_series=max_series,
                **walls)  # wall_time_s (every call), wall_time_this_call_s, runs_this_call: simstudies.WallClock
    rf.write_json(out / "summary.json", summ)
    rf.atomic_write_text(out / "report.md", report_markdown(summ))
    if figures and ordered:
        from ..plotting.robustness import plot_robustness

        _say(progress, f"robustness: figures into {out}")
        rf.figures_into(out, lambda d: plot_robustness(ordered, summ, d))
    return summ


def report(rows: list[dict], unc: Uncertainty, criteria: Criteria, inert: dict[str, str] | None = None) -> dict:
    """Success probability with 95 % intervals, the metrics' distributions and the drivers of failure.

    The verdict is recomputed from the rows (:func:`.criteria.verdict`) under ``criteria`` (the
    top-level ``passed``, ``success_probability``, ``ci95_*``, ``failure_reasons`` as codes) and
    under :data:`.criteria.STRICT` (``strict``: the same keys), so a study reads the same whichever
    criteria its rows were judged by when they ran.

    Metrics: the distribution of each per-run metric over the runs that
    finished (``metrics_runs``); a run stopped early (or refused) has values
    truncated at its stop, so it is left out and counted (``metrics_excluded``).

    Drivers: for each parameter the Spearman rank correlation with the worst
    metric (:data:`WORST_METRIC`; a run stopped early or in error ranks worst,
    +inf, :data:`WORST_RANKING`) and with the failure indicator (1 = failed),
    and the failure rate in each fifth of the runs sorted by the parameter
    (:func:`binned_failure_rates`) with its range, the sensitivity index the
    drivers are ordered by when some but not all runs failed (else by the worst
    metric's correlation). ``inert``: the parameters with no effect in the
    maneuver (:func:`no_effect`), left out of the drivers (``no_effect``).
    """
    n = len(rows)
    study, strict = verdict(rows, criteria), verdict(rows, STRICT)  # recomputed from the rows, both sets
    k = study["passed"]
    inert = dict(inert or {})
    finished = [r for r in rows if not (r.get("stopped") or r.get("error"))]
    metrics = {}
    for m in METRICS:
        v = np.array([math.nan if r.get(m) is None else r[m] for r in finished], float)
        v = v[np.isfinite(v)]
        metrics[m] = ({"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
                       "p05": float(np.percentile(v, 5)), "median": float(np.median(v)),
                       "p95": float(np.percentile(v, 95)), "max": float(v.max())} if len(v) else {})
    worst = np.array([math.inf if (r.get("stopped") or r.get("error")) else r.get(WORST_METRIC, math.nan)
                      for r in rows], float)
    failed = np.array([0.0 if ok else 1.0 for ok in study.pop("passed_by_run")])
    strict.pop("passed_by_run")
    drivers = []
    for name in unc.names:
        if name in inert:
            continue
        x = np.array([r["params"][name] for r in rows], float)
        rw = spearman(x, worst) if n > 1 else math.nan
        rf_ = spearman(x, failed) if n > 1 and 0 < k < n else math.nan
        rates = binned_failure_rates(x, failed, DRIVER_BINS)
        spread = float(np.max(rates) - np.min(rates)) if np.all(np.isfinite(rates)) and 0 < k < n else math.nan
        # None (JSON null) where a number is undefined: no spread, too few runs, no failure at all
        drivers.append({"parameter": name, "spearman_worst": rw if math.isfinite(rw) else None,
                        "spearman_failure": rf_ if math.isfinite(rf_) else None,
                        "failure_rate_by_quintile": [float(r) for r in rates] if np.all(np.isfinite(rates)) else None,
                        "failure_rate_range": spread if math.isfinite(spread) else None})
    key = "failure_rate_range" if 0 < k < n and n >= DRIVER_BINS else "spearman_worst"
    drivers.sort(key=lambda d: -abs(d[key]) if d[key] is not None else 0.0)
    return {
        **study,  # runs, passed, failed, success_probability, ci95_*, failure_reasons (codes), criteria
        "strict": strict,  # the same under criteria.STRICT: any unmet step fails
        "worst_metric": WORST_METRIC,
        "worst_metric_ranking": WORST_RANKING,
        "metrics": metrics,
        "metrics_runs": len(finished),
        "metrics_excluded": n - len(finished),
        "drivers": drivers,
        "drivers_ranked_by": key,
        "no_effect": inert,
        "parameters": {d.name: {"distribution": d.kind, "low": d.low, "high": d.high, "unit": d.unit,
                                "source": d.source} for d in unc.parameters},
    }
