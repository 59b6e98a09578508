"""The smallest actuator with the gains re-tuned at each step (``supercav tune --minimise NAME
--retune``): at each limit the bisection tries (:func:`.tune_actuator.min_actuator`), a small
tuning of the gains with the limit fixed at that value, then the step's runs with the best gains
found, so that a limit holds when the best gains found for it hold the mission.

* **The tuning at a step** is a :mod:`.tune_search` CMA-ES search of the default design
  variables (or ``Retune.design_vars``) from the scenario's gains, with its own budget
  (``train`` samples, at most ``max_evals`` candidates, the start included), the limit in the
  plant and the controller at the step's value. Its training sample is the tuning run's
  (seed ``seed``, noise seeds ``seed + i``) and the same at every step, so two steps' tunings
  differ only by the limit; the step's held-out judgement is the bisection's own sample
  (seed ``seed + 2,000,000``), disjoint from it.
* **Never worse than the fixed gains.** Candidate 0 of every step's tuning is the scenario's
  gains, and the step flies the candidate of least training fitness (ties: the earliest), so on
  the step's training sample the re-tuned gains do at least as well as the fixed ones.
* **Stored and resumable**: step k's tuning runs are the study store ``retune/step_k`` beside
  ``actuator/`` (its manifest names the limit's value); the search is a deterministic function
  of the stored rows, so a resumed bisection re-tunes to the same gains and gives the same bracket.
"""

from __future__ import annotations

from dataclasses import dataclass

from . import runfolder as rf
from .sampling import sample
from .store import StudyStore
from .tune import DEFAULT_DESIGN_VARS, Optimiser, TuneStudy, _generations, _manifest
from .tune_objective import Objective
from .tune_search import Training, search

__all__ = ["Retune", "Retuner"]


@dataclass(frozen=True)
class Retune:
    """The tuning budget of each bisection step (``--retune-train``, ``--retune-evals``).

    Attributes
    ----------
    train : int, training samples of each step's tuning
    max_evals : int, candidates at most, the start (the scenario's gains) included
    design_vars : tuple of str, the gains tuned (FREE_PARAMETERS names; never the limit searched)
    popsize : int or None, CMA-ES's population; None: its default 4 + floor(3 ln n)
    sigma0 : float, CMA-ES's initial step (unit-cube units)
    """

    train: int = 20
    max_evals: int = 12
    design_vars: tuple[str, ...] = DEFAULT_DESIGN_VARS
    popsize: int | None = None
    sigma0: float = 0.15


class Retuner:
    """The design flown at each bisection step: the gains tuned for the step's limit.

    Parameters
    ----------
    runner : DesignRunner, whose design variables are the gains, then the limit (last)
    gains : DesignSpace, the gains' space (started at the scenario's gains)
    retune : Retune, the budget
    study : TuneStudy, the seed, the objective and the model-mismatch setting
    penalty : float, what a failed run counts as
    out : Path, the ``--minimise`` folder (the stores go to ``out/retune/step_k``)
    opts : RunOptions
    """

    def __init__(self, runner, gains, retune: Retune, study: TuneStudy, penalty: float, out, opts):
        self.runner, self.gains, self.retune, self.study, self.penalty = runner, gains, retune, study, penalty
        self.out, self.opts = out, opts
        self.objective = Objective(study.metric, study.alpha, penalty)

    @property
    def config(self) -> dict:
        """What the actuator store's runs depend on beside the limit (for its manifest)."""
        r = self.retune
        return {"design_vars": list(self.gains.names), "start": list(self.gains.start), "train": r.train,
                "max_evals": r.max_evals, "popsize": r.popsize, "sigma0": r.sigma0, "seed": self.study.seed,
                "metric": self.study.metric, "alpha": self.study.alpha, "failure_value": self.penalty}

    def __call__(self, k: int, value: float) -> tuple[list[float], dict]:
        """Step ``k``'s design (the tuned gains, then ``value``) and the record of its tuning."""
        r, st, runner = self.retune, self.study, self.runner
        opt = Optimiser(self.gains.to_unit(self.gains.start), r.sigma0, r.popsize, st.seed + 1)
        gens = _generations(r.max_evals, opt.popsize)
        samples = sample(runner.sampled, r.train, st.seed, "lhs")
        seeds = [st.seed + i for i in range(r.train)]
        n_cand = 1 + gens * opt.popsize
        sub = TuneStudy(design_vars=self.gains.names, train=r.train, seed=st.seed, max_evals=r.max_evals,
                        popsize=r.popsize, sigma0=r.sigma0, metric=st.metric, alpha=st.alpha, known=st.known,
                        maneuver=st.maneuver)
        man = _manifest(runner.model, runner.scenario, sub, runner.sampled, self.gains, self.penalty, opt.popsize)
        name = runner.space.names[-1]
        man["config"]["fixed_limit"] = {name: float(value)}
        man = rf.manifest("tune", {k_: v for k_, v in man["config"].items() if k_ not in ("study", "package_version")})
        folder = self.out / "retune" / f"step_{k}"
        store = StudyStore.open(folder, man, fresh=self.opts.fresh, progress=self.opts.progress,
                                valid_id=lambda i: isinstance(i, int) and 0 <= i < n_cand * r.train)
        self.opts.say(f"tune: step {k}: re-tuning {len(self.gains.names)} gains at {name} = {value:.4g} "
                      f"({n_cand} candidates x {r.train} runs)")
        try:
            history = search(runner, self.gains, opt, gens, store, Training(samples, seeds, self.objective),
                             self.opts.say, complete=lambda d: [*map(float, d), float(value)])
        finally:
            store.close()
        best = min(history, key=lambda h: (h["fitness"], h["candidate"]))
        design = [best["design"][n] for n in self.gains.names] + [float(value)]
        rec = {"store": str(folder), "candidates": len(history), "train": r.train,
               "start_fitness": history[0]["fitness"], "start_passed_train": history[0]["passed"],
               "tuned_fitness": best["fitness"], "tuned_passed_train": best["passed"],
               "tuned_candidate": best["candidate"], "gains": best["design"]}
        return design, rec
