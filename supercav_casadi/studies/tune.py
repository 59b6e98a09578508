"""``supercav tune``: robust design of the controller gains, guidance settings or actuator limits.

The problem: choose the design variables x (:mod:`.tune_space`, bounded, scaled to the unit cube)
to minimise a risk measure of a per-run metric over the uncertainty (:mod:`.tune_objective`:
default the CVaR at 90 % of the maximum cross-track, a failed run counted as twice the
cross-track limit), each candidate judged on the same training sample.

* **Common random numbers.** The training sample (``train`` Latin-hypercube samples of the
  uncertainty file, seed ``seed``; run i's noise seed ``seed + i``) is drawn once; every candidate
  is run on exactly these samples and seeds (:meth:`.tune_eval.DesignRunner.tasks`), so the
  fitness differences are the design's, not the draw's.
* **The optimiser.** CMA-ES (the ``cma`` package, ask/tell) on the unit cube with its bound
  handling, ``sigma0`` in cube units, its own seed ``seed + 1`` (``cma`` takes 0 for "from the
  clock"), the global NumPy generator it draws from kept apart from the caller's. Candidate 0
  is the starting design (the scenario's values), then whole generations of ``popsize``
  candidates while the evaluations allowed (``max_evals``, the start included) last.
* **Stored and resumable.** Every run is a row of the study store ``train/`` (id
  ``candidate x train + sample``). The optimiser is deterministic given its seed and the
  fitness values it is told, so a resumed run replays it from the stored rows and runs only
  what is missing: a killed tuning run ends with the same history as one never killed. A row
  stored for a candidate must carry that candidate's design (else the store was made by
  another optimiser version: refused, naming the candidate).
* **Output.** ``summary.json`` (the history: each candidate's design and fitness, the best and
  median per generation), ``tuned.toml`` (the start scenario with the best design and its
  provenance, :mod:`.tune_toml`), the held-out validation (:mod:`.tune_validate`) and figures
  (:mod:`supercav_casadi.plotting.tune`).
"""

from __future__ import annotations

import datetime
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from . import runfolder as rf
from .engine import STORE_LAYOUT, study_config
from .options import RunOptions
from .robustness import check_fuel
from .sampling import sample
from .store import StudyStore
from .tune_eval import DesignRunner
from .tune_objective import Objective, default_penalty
from .tune_search import Training, search
from .tune_space import design_bounds, make_space
from .tune_toml import tuned_toml
from .uncertainty import Uncertainty, load_uncertainty

__all__ = ["DEFAULT_DESIGN_VARS", "TuneStudy", "require_cma", "check_budget", "tune", "Optimiser", "design_mids"]

#: The design variables when none are named: the yaw loop of the path controller (``rbfnn_robust``):
#: the sliding surface's slope, its reaching and switching gains, the LOS lookahead, the heading
#: reference filter and the robust estimator's adaptation rate and leakage.
DEFAULT_DESIGN_VARS = ("smc_C_psi", "smc_k_psi", "smc_eps_psi", "guidance_lookahead_m", "guidance_filter_omega",
                       "rbf_robust_gamma_q", "rbf_robust_leak")


def require_cma():
    """The ``cma`` module, or one line saying how to install it."""
    try:
        # deferred: an optional extra, imported only when used
        import cma
    except ImportError:
        raise ValueError("supercav tune needs the CMA-ES package cma: pip install 'supercav_casadi[tune]' "
                         "(or pip install cma)") from None
    return cma


@dataclass(frozen=True)
class TuneStudy:
    """What a tuning run computes (how it runs is a :class:`.options.RunOptions`).

    Attributes
    ----------
    design_vars : tuple of str, the design variables (FREE_PARAMETERS names)
    narrower : tuple, ``(name, low, high)`` bounds inside the bounds file's (``--var``)
    bounds_file : str or None, the design-bounds file (None: the package's)
    unc : Uncertainty or None, None: the package's ``models/uncertainty/yang2023.toml``
    metric : str, the per-run metric (a robustness row column)
    alpha : float, the CVaR level (0.9: the mean of the worst 10 %)
    failure_value : float or None, what a failed run counts as; None: twice the cross-track limit
    train : int, the training sample's size
    seed : int, the training sample's seed and first noise seed; the optimiser's is seed + 1
    max_evals : int, the candidates evaluated at most (the start included)
    popsize : int or None, CMA-ES's population; None: its default 4 + floor(3 ln n)
    sigma0 : float, CMA-ES's initial step (unit-cube units)
    known : bool, the controller knows the sampled vehicle (default model mismatch)
    maneuver : str, the maneuver's name (manifest)
    """

    design_vars: tuple[str, ...] = DEFAULT_DESIGN_VARS
    narrower: tuple = ()
    bounds_file: str | None = None
    unc: Uncertainty | None = None
    metric: str = "max_cross_track_m"
    alpha: float = 0.9
    failure_value: float | None = None
    train: int = 200
    seed: int = 0
    max_evals: int = 60
    popsize: int | None = None
    sigma0: float = 0.15
    known: bool = False
    maneuver: str = "path"


class Optimiser:
    """CMA-ES (``cma``) in ask/tell form, on the unit cube, with a NumPy global-generator state of
    its own (``cma`` draws from ``np.random``; nothing else this process does may move it)."""

    def __init__(self, x0, sigma0: float, popsize: int | None, seed: int):
        cma = require_cma()
        opts = {"bounds": [0.0, 1.0], "seed": int(seed), "verbose": -9, "verb_log": 0, "verb_disp": 0,
                "maxfevals": float("inf")}
        if popsize:
            opts["popsize"] = int(popsize)
        if len(x0) == 1:  # cma 4.x's cap on a coordinate's std (1/3 of its range) fails in one dimension
            opts["maxstd_boundrange"] = 1e9
        self._es = self._apart(lambda: cma.CMAEvolutionStrategy(list(map(float, x0)), float(sigma0), opts))
        self.popsize = int(self._es.popsize)

    def _apart(self, fn):
        saved = np.random.get_state()
        try:
            if hasattr(self, "_state"):
                np.random.set_state(self._state)
            out = fn()
            self._state = np.random.get_state()
            return out
        finally:
            np.random.set_state(saved)

    def ask(self) -> list[np.ndarray]:
        return [np.asarray(x, float) for x in self._apart(self._es.ask)]

    def tell(self, xs, fs) -> None:
        self._apart(lambda: self._es.tell(xs, [float(f) for f in fs]))


def check_budget(study: TuneStudy) -> int:
    """The generations ``study.max_evals`` allows (CMA-ES's default population 4 + floor(3 ln n)
    unless ``popsize``); a budget without one whole generation refused in one line, before any work."""
    pop = study.popsize or 4 + int(3 * math.log(len(study.design_vars)))
    return _generations(study.max_evals, pop)


def _generations(max_evals: int, popsize: int) -> int:
    g = (max_evals - 1) // popsize
    if g < 1:
        raise ValueError(f"--max-evals {max_evals}: the start and one generation of {popsize} candidates need "
                         f"at least {popsize + 1}")
    return g


def tune(model, scenario, opts: RunOptions, study: TuneStudy, start_text: str | None = None) -> dict:
    """Run a tuning study into ``opts.out``; its summary (also ``summary.json``).

    ``scenario``: the maneuver's, with the starting design's gains; ``start_text``: the text of
    its scenario file (the tuned file is written from it; None: ``scenario.source``'s).
    """
    st = study
    unc = st.unc or load_uncertainty(params=model.params)
    criteria = unc.criteria
    penalty = st.failure_value if st.failure_value is not None else default_penalty(st.metric, criteria)
    check_fuel(scenario, model.params, unc)
    check_budget(st)
    out = opts.folder("tune")
    # the start from the loop's nominal values needs the loop: its space is made in two steps
    probe = make_space(st.design_vars, design_mids(st), st.narrower, st.bounds_file)
    runner = DesignRunner(model, scenario, unc, probe, st.known, opts)
    space = make_space(st.design_vars, runner.nominal(), st.narrower, st.bounds_file)
    runner.space = space
    opt = Optimiser(space.to_unit(space.start), st.sigma0, st.popsize, st.seed + 1)
    gens = _generations(st.max_evals, opt.popsize)
    n = st.train
    samples = sample(unc, n, st.seed, "lhs")
    seeds = [st.seed + i for i in range(n)]
    n_cand = 1 + gens * opt.popsize
    man = _manifest(model, scenario, st, unc, space, penalty, opt.popsize)
    store = StudyStore.open(out / "train", man, fresh=opts.fresh,
                            valid_id=lambda i: isinstance(i, int) and 0 <= i < n_cand * n, progress=opts.progress)
    try:
        training = Training(samples, seeds, Objective(st.metric, st.alpha, penalty))
        history = search(runner, space, opt, gens, store, training, opts.say)
    finally:
        store.close()
    summ = _summary(st, space, history, penalty, unc, opt.popsize, gens)
    sc_path = Path(scenario.source) if scenario.source else None
    text = start_text if start_text is not None else (sc_path.read_text() if sc_path and sc_path.is_file() else "")
    rf.atomic_write_text(out / "tuned.toml", tuned_toml(text, summ["tuned"], _provenance(st, summ, unc, scenario)))
    summ["tuned_file"] = str(out / "tuned.toml")
    rf.write_json(out / "summary.json", summ)
    return summ


def design_mids(st: TuneStudy) -> dict:
    """The middle of each design variable's bounds, narrowed by ``--var``: a value the narrowed
    space accepts, to build the loop before its nominal values are known."""
    b = {n: (lo, hi) for n, (lo, hi, _) in design_bounds(st.design_vars, st.bounds_file).items()}
    b.update({n: (lo, hi) for n, lo, hi in st.narrower if n in b})
    return {n: 0.5 * (lo + hi) for n, (lo, hi) in b.items()}


def _summary(st: TuneStudy, space, history: list[dict], penalty: float, unc, popsize: int, gens: int) -> dict:
    best = min(history, key=lambda r: (r["fitness"], r["candidate"]))
    start = history[0]
    per_gen = []
    so_far = math.inf
    for g in range(gens + 1):
        fs = [r["fitness"] for r in history if r["generation"] == g]
        so_far = min(so_far, min(fs))
        per_gen.append({"generation": g, "best": min(fs), "median": float(np.median(fs)), "best_so_far": so_far})
    u = space.to_unit([best["design"][n] for n in space.names])  # within 1 % of the cube's face
    at_bound = [n for n, x in zip(space.names, u) if min(x, 1.0 - x) <= 0.01]
    return {
        "study": "tune", "design_vars": list(space.names),
        "bounds": {n: {"low": lo, "high": hi, "source": s}
                   for n, lo, hi, s in zip(space.names, space.low, space.high, space.sources)},
        "metric": st.metric, "risk": f"CVaR{round(100 * st.alpha)}", "alpha": st.alpha, "failure_value": penalty,
        "train": st.train, "seed": st.seed, "optimiser": "CMA-ES (cma)", "optimiser_seed": st.seed + 1,
        "popsize": popsize, "sigma0": st.sigma0, "generations": gens, "evaluations": len(history),
        "max_evals": st.max_evals, "start": start["design"], "start_fitness": start["fitness"],
        "tuned": best["design"], "tuned_fitness": best["fitness"], "tuned_candidate": best["candidate"],
        "tuned_passed_train": best["passed"], "start_passed_train": start["passed"],
        "at_bounds": at_bound, "history": history, "per_generation": per_gen,
        "uncertainty": unc.source, "uncertainty_sha256": unc.digest,
        "controller_knows_vehicle": bool(st.known), "maneuver": st.maneuver,
    }


def _shown(path) -> str:
    """A path as the provenance shows it: from ``models/`` when it is a package file (machine-independent)."""
    text = str(path)
    mark = "supercav_casadi/models/"
    return text[text.index(mark) + len("supercav_casadi/"):] if mark in text else text


def _provenance(st: TuneStudy, summ: dict, unc, scenario) -> list[str]:
    # deferred: an optional extra, imported only when used
    import cma

    return [f"start scenario: {_shown(scenario.source)}; maneuver {st.maneuver}; controller {scenario.controller}; "
            f"model mismatch: {'no' if st.known else 'yes (the controller flies the nominal vehicle)'}",
            f"uncertainty: {_shown(unc.source)} (sha256 {unc.digest})",
            f"objective: {summ['risk']} of {st.metric}, a failed run counted as max(metric, {summ['failure_value']:g})",
            f"training sample: {st.train} LHS samples, seed {st.seed} (noise seeds {st.seed}..{st.seed + st.train - 1})",
            f"optimiser: CMA-ES (cma {cma.__version__}), seed {st.seed + 1}, popsize {summ['popsize']}, "
            f"sigma0 {st.sigma0:g}; {summ['evaluations']} of at most {st.max_evals} evaluations",
            f"fitness: start {summ['start_fitness']:.6g}, tuned {summ['tuned_fitness']:.6g} (candidate "
            f"{summ['tuned_candidate']}); training passes: start {summ['start_passed_train']}/{st.train}, tuned "
            f"{summ['tuned_passed_train']}/{st.train}",
            "start design: " + ", ".join(f"{k} = {v:.6g}" for k, v in summ["start"].items()),
            "tuned design: " + ", ".join(f"{k} = {v:.6g}" for k, v in summ["tuned"].items()),
            f"made {datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} by "
            f"supercav_casadi {__version__}"]


def _manifest(model, scenario, st: TuneStudy, unc, space, penalty: float, popsize: int) -> dict:
    cma = require_cma()
    cfg = study_config(model, scenario.with_(seed=st.seed), maneuver=st.maneuver, train=st.train,
                       controller_knows_vehicle=bool(st.known), criteria=rf.jsonable(unc.criteria),
                       uncertainty={"file_sha256": unc.digest, "parameters": list(unc.names),
                                    "distributions": rf.jsonable(list(unc.parameters))},
                       tune={"design_vars": list(space.names), "low": list(space.low), "high": list(space.high),
                             "start": list(space.start), "metric": st.metric, "alpha": st.alpha,
                             "failure_value": penalty, "max_evals": st.max_evals, "popsize": popsize,
                             "sigma0": st.sigma0, "cma": cma.__version__},
                       layout=STORE_LAYOUT)
    man = rf.manifest("tune", cfg)
    man["files"] = {"model": str(model.params.source), "uncertainty": unc.source,
                    "path": str(scenario.path_file) if scenario.path_file else None}
    return man
