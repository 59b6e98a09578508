"""The CMA-ES search of ``supercav tune``, shared by a tuning run (:func:`.tune.tune`) and the
re-tuning at each step of the actuator bisection (:mod:`.tune_retune`).

Candidate 0 is the starting design; then ``gens`` whole generations of the optimiser's
population, each generation's runs (popsize x the training sample) in one batch into the study
store. Every candidate is run on the same samples and noise seeds (common random numbers); the
optimiser is a deterministic function of its seed and the fitness values it is told, so a
resumed search replays the stored rows and runs only what is missing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tune_objective import Objective, fitness

__all__ = ["Training", "search", "check_design"]


@dataclass(frozen=True)
class Training:
    """What every candidate is judged on.

    Attributes
    ----------
    samples : sequence, the training sample (file units, the sampled uncertainty's order)
    seeds : sequence of int, each sample's noise seed
    objective : Objective, the fitness (risk, metric, penalty)
    """

    samples: object
    seeds: object
    objective: Objective


def search(runner, space, opt, gens: int, store, training: Training, say, complete=None) -> list[dict]:
    """The history (one record a candidate: design, generation, fitness, passes) of the search.

    Parameters
    ----------
    runner : DesignRunner, whose loop's design variables are ``space``'s (and, with ``complete``, more)
    space : DesignSpace, the variables searched (the optimiser's cube)
    opt : :class:`.tune.Optimiser`, started at ``space.start``
    gens : int, whole generations after the start
    store : StudyStore, the runs (id ``candidate x len(seeds) + sample``)
    training : Training, the sample, its noise seeds and the objective
    say : callable, one line of progress a generation
    complete : callable or None, a searched design -> the runner's design (e.g. a fixed limit
        appended); None: the searched design itself
    """
    samples, seeds, objective = training.samples, training.seeds, training.objective
    n = len(seeds)
    complete = complete or (lambda d: list(d))
    history: list[dict] = []

    def evaluate(first: int, designs, generation: int) -> list[dict]:
        tasks = [t for j, d in enumerate(designs) for t in runner.tasks((first + j) * n, samples, seeds, complete(d))]
        rows = runner.run(store, f"tune generation {generation}", tasks, len(tasks))
        recs = []
        for j, d in enumerate(designs):
            k = first + j
            rs = [rows[k * n + i] for i in range(n)]
            check_design(rs, space, d, k)
            recs.append({"candidate": k, "generation": generation, "design": space.as_dict(d),
                         **fitness(rs, objective.metric, objective.alpha, objective.penalty)})
            history.append(recs[-1])
        say(f"tune: generation {generation}: best {min(r['fitness'] for r in recs):.4g}, "
            f"candidates {first}-{first + len(designs) - 1}")
        return recs

    evaluate(0, [np.array(space.start)], 0)
    for g in range(1, gens + 1):
        us = opt.ask()
        recs = evaluate(1 + (g - 1) * opt.popsize, [space.from_unit(u) for u in us], g)
        opt.tell(us, [r["fitness"] for r in recs])
    return history


def check_design(rows: list[dict], space, design, k: int) -> None:
    """Refuse stored runs of candidate ``k`` made with another design (another optimiser version)."""
    for r in rows:
        got = [r["params"].get(n) for n in space.names]
        if any(g is None or float(g) != float(v) for g, v in zip(got, design)):
            raise ValueError(f"tune: the stored runs of candidate {k} were made with another design "
                             f"({dict(zip(space.names, got))}, now {space.as_dict(design)}): another optimiser "
                             "version? Run with --fresh to start over")
