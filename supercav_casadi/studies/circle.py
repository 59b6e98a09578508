"""The single-run studies of the paper: a steady turn (``supercav simulate circle``) and
Section 4.2's disturbed circle (``supercav simulate disturbed-circle``), each into a run folder
(:mod:`.runfolder`: ``manifest.json``, ``config.json``, ``timeseries.npz``/``.csv``,
``summary.json`` and the figures)."""

from __future__ import annotations

import math

from ..model import VehicleModel
from ..simulation.runner import SimResult
from ..simulation.scenario import Scenario, check_duration
from . import runfolder as rf
from .engine import _run, _say, _start
from .options import RunOptions
from .paper import PAPER
from .presets import PATH_CONTROLLER, disturbed_disturbance
from .runfolder import figures_into, write_run

__all__ = ["circle", "disturbed_circle"]


def circle(model: VehicleModel, scenario: Scenario, opts: RunOptions, backend: str = "fast") -> SimResult:
    """``supercav simulate circle``: one steady turn at the commanded yaw rate, into the run
    folder ``opts.out`` (``path``: the back-end, ``fast`` or ``ipopt``)."""
    check_duration(scenario, model.params)
    out = _start(opts.folder("circle"), "circle", model, scenario, opts.fresh, path_kind=backend)
    label = f"circle {math.degrees(scenario.yaw_rate):g} deg/s"
    res = _run(model, scenario, backend, opts.build_dir, opts.progress, label)
    opts.say(f"writing {out}" + (" and its figures" if opts.figures else ""))
    write_run(out, model, scenario, res, opts.figures)
    return res



def disturbed_circle(model: VehicleModel, scenario: Scenario, opts: RunOptions, backend: str = "fast") -> dict:
    """``supercav simulate disturbed-circle`` (Section 4.2): RBFNN-SMC against
    plain SMC with D_q = D_w = 6 sin(0.3 t), and beside them the RBFNN-SMC with
    the estimator that does not collapse (:data:`.presets.PATH_CONTROLLER`), into ``opts.out``."""
    check_duration(scenario, model.params)
    figures, progress = opts.figures, opts.progress
    out = _start(opts.folder("disturbed-circle"), "disturbed-circle", model, scenario, opts.fresh,
                 controller=f"rbfnn, smc and {PATH_CONTROLLER}", path_kind=backend)
    results = {}
    for ctrl in ("rbfnn", "smc", PATH_CONTROLLER):
        sc = scenario.with_(controller=ctrl, disturbance=disturbed_disturbance(scenario.disturbance))
        res = _run(model, sc, backend, opts.build_dir, progress, f"disturbed circle, {ctrl}")
        _say(progress, f"disturbed circle, {ctrl}: writing {out / ctrl}" + (" and its figures" if figures else ""))
        write_run(out / ctrl, model, sc, res, figures)
        results[ctrl] = res
    summary = {k: r.summary for k, r in results.items()}
    summary["paper"] = {"rbfnn_max_deviation_m": PAPER["disturbed_max_deviation_rbfnn_m"],
                        "smc_max_deviation_m": PAPER["disturbed_max_deviation_smc_m"]}
    rf.write_json(out / "summary.json", summary)
    if figures:
        # deferred: matplotlib only when figures are drawn
        from ..plotting.sim import plot_comparison

        _say(progress, f"disturbed circle: figures into {out}")
        figures_into(out, lambda d: plot_comparison(results["rbfnn"], results["smc"], d))
    return {"results": results, "summary": summary}
