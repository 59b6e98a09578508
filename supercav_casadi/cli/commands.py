"""The commands of ``supercav``: check the output places, load, run, emit.

Each command checks every place it will write (and the compiled-code cache
when it compiles) before anything is computed, then loads the vehicle and
scenario, then runs. Results go out through :func:`emit`.

Its function-level imports are deferred: `supercav --help`, a command's help and a refused flag
must import no CasADi, NumPy, matplotlib or study (tests/test_registry.py), so every command imports
what it runs inside its function; :mod:`..studies.lock` needs ``fcntl`` (POSIX only), and the help
runs without it.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

from ..params import load_params
from ..simulation.maneuvers import load_maneuvers
from ..studies import presets
from ..studies.registry import resolve, study_commands
from . import checks, data_commands, text
from .output import emit, progress

__all__ = ["COMMANDS", "command", "emit", "progress"]


def _check_out(folder, flag: str = "--out") -> Path:
    from ..build import check_writable

    return check_writable(folder, flag)


def _check_build(args) -> None:
    """The folder of compiled code: made 0700, refused when another user owns it or others may write it."""
    from ..build import cache_folder
    from ..verify import secure_folder

    if getattr(args, "path", "fast") != "fast":
        return
    if args.build_dir is not None:
        secure_folder(args.build_dir, "--build-dir")
    else:
        cache_folder()


def _check_scheduler(args) -> None:
    """A bad --scheduler, or one without Dask installed: one line before any work."""
    if getattr(args, "scheduler", None) is None:
        return
    from ..studies.batch import check_scheduler

    check_scheduler(args.scheduler)


def _study_out(args, build: bool = True) -> Path:
    """A batch study's checks before any work, in this order: --scheduler (a refused command
    leaves no folder behind), --out and its lock (held to the end of the command, figures included:
    another process on it is refused, :mod:`..studies.lock`), then the compiled-code cache; the folder."""
    from ..studies.lock import acquire

    _check_scheduler(args)
    out = _check_out(args.out)
    note = acquire(out)  # released by main() on the way out
    if note:
        progress(note)
    if build:
        _check_build(args)
    return out


def _run_options(args, out):
    """The :class:`..studies.options.RunOptions` of a study command: its folder and the flags of how it runs."""
    from ..studies.options import RunOptions
    from ..studies.series import MAX_SERIES

    return RunOptions(out=out, fresh=getattr(args, "fresh", False), workers=getattr(args, "workers", 1),
                      scheduler=getattr(args, "scheduler", None), build_dir=getattr(args, "build_dir", None),
                      progress=progress, keep=getattr(args, "keep_series", None),
                      max_series=getattr(args, "max_series", MAX_SERIES),
                      figures=not getattr(args, "no_figures", False))


def _model(args):
    params = load_params(args.model)  # a bad file is refused before CasADi is imported
    from ..model import VehicleModel

    return VehicleModel.build(params)


def _check_time(model, t: float, flag: str = "--time") -> None:
    p = model.params
    if p.mdot < 0 and t >= p.m0 / -p.mdot:
        raise ValueError(f"{flag} {t:g} s is past the fuel: the mass m0 + mdot t reaches zero at "
                         f"t = m0/|mdot| = {p.m0 / -p.mdot:.1f} s")


def _scenario(args, **kw):
    from ..simulation.scenario import load_scenario

    if getattr(args, "disturbance_units", None):
        kw["disturbance_units"] = args.disturbance_units
    if getattr(args, "integrator", None):
        kw["integrator"] = args.integrator
    sc = load_scenario(args.scenario, **kw)
    if sc.integrator != "rk" and getattr(args, "path", "fast") == "fast":
        raise ValueError(f"--integrator {sc.integrator}: the variable-step reference is not compiled; "
                         "add --backend fast-vm (or --backend ipopt)")
    return sc


def _check_duration(model, sc, flag: str = "--duration") -> None:
    from ..simulation.scenario import check_duration

    check_duration(sc, model.params, what=flag)


def cmd_params(args) -> int:
    model = _model(args)
    d = model.derived()
    d["planing_onset_sway_m_s"] = model.planing_onset_sway()
    d["model_file"] = str(model.params.source)
    emit(args, d, text.params_text)
    return 0


def cmd_trim(args) -> int:
    from ..allocation.trim import TurnTrim

    model = _model(args)
    _check_time(model, args.time)
    res = TurnTrim(model, t=args.time).solve(math.radians(args.yaw_rate))
    d = res.as_dict()
    d["yaw_rate_deg_s"] = float(args.yaw_rate)  # as asked, not round-tripped through radians
    emit(args, d, text.trim_text)
    return 0 if res.feasible else 1


def cmd_max_yaw_rate(args) -> int:
    from ..allocation.trim import max_yaw_rate

    model = _model(args)
    _check_time(model, args.time)
    progress("max-yaw-rate: solving the trim NLP" + ("" if args.no_check else " and the bisection cross-check"))
    res = max_yaw_rate(model, t=args.time, check=not args.no_check)
    emit(args, res.as_dict(model.params.V), text.max_yaw_rate_text)
    return 0 if res.trim.feasible else 1


def cmd_envelope(args) -> int:
    from ..studies.envelope import envelope_study
    from ..studies.texts import wall_text

    out = _study_out(args, build=False)  # its NLPs use no compiled-code cache
    model = _model(args)
    summary = envelope_study(model.params, _run_options(args, out))
    emit(args, summary, lambda s: f"wrote {s['csv']} and {', '.join(s['figures'])}; " + wall_text(s, "points"))
    return 0


def cmd_sensitivity(args) -> int:
    from ..allocation.sensitivity import SENSITIVITY_PARAMETERS, format_sensitivity_table, sensitivity_table

    params = load_params(args.model)
    progress("sensitivity: solving the max-yaw-rate NLP and its KKT system" + (" and finite differences"
                                                                               if args.fd else ""))
    d = sensitivity_table(params, names=tuple(args.params or SENSITIVITY_PARAMETERS), fd=args.fd)
    emit(args, d, format_sensitivity_table)
    return 0


def cmd_calibrate(args) -> int:
    from ..build import check_writable
    from ..studies.calibrate import calibrate, from_shown, write_calibration

    if args.write is not None:
        w = Path(args.write)
        if w.is_dir():
            raise ValueError(f"--write {w}: is a directory, not a file")
        check_writable(w.parent if str(w.parent) else ".", "--write")
    params = load_params(args.model)
    progress(f"calibrate: {args.param} for a maximum steady yaw rate of {args.target_yaw_rate:g} deg/s")
    d = calibrate(params, args.param, args.target_yaw_rate,
                  lo=from_shown(args.param, args.low), hi=from_shown(args.param, args.high))
    if args.write:
        d["written"] = str(write_calibration(d, args.write, base=args.model))
    emit(args, d, text.calibrate_text)
    return 0


def cmd_codegen(args) -> int:
    from ..build import find_c_compiler
    from ..codegen.allocator import build_allocator, generate_allocator

    out = _check_out(args.out)
    if args.build and find_c_compiler() is None:
        raise ValueError("--build needs a C compiler (gcc or cc) on PATH")
    if args.build and args.target == "cortex-m7" and shutil.which("arm-none-eabi-gcc") is None:
        raise ValueError("--target cortex-m7 --build needs arm-none-eabi-gcc on PATH "
                         "(Debian: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    if args.build and args.mex:
        from ..codegen.mex import find_octave

        if find_octave() is None:
            raise ValueError("--mex --build needs GNU Octave and mkoctfile on PATH "
                             "(Debian: apt-get install octave liboctave-dev); without --build, --mex only writes")
    _check_build(args)
    model = _model(args)
    if args.controller:
        return _codegen_controller(args, model, out)
    progress(f"codegen: generating the C allocator and {args.cases} Ipopt reference cases into {out}")
    out = generate_allocator(model, out, max_iter=args.max_iter, n_cases=args.cases, target=args.target,
                             build_dir=args.build_dir, mex=args.mex)
    return _codegen_done(args, out, build_allocator, "allocator")


def _codegen_done(args, out, build, what: str) -> int:
    """List the written files, run make when asked, report."""
    msg = {"out": str(out), "files": sorted(p.name for p in out.iterdir() if not p.name.startswith("."))}
    if args.build:
        progress(f"codegen: make in {out}")
        build(out)
        msg["built"] = True
        if args.mex:
            from ..codegen.mex import build_mex

            progress(f"codegen: mkoctfile --mex in {out}")
            msg["mex"] = build_mex(out).name
    emit(args, msg, lambda m: f"wrote the C {what} to {m['out']}: {', '.join(m['files'])}")
    return 0


def _codegen_controller(args, model, out) -> int:
    from ..codegen.controller import build_controller, generate_controller

    sc = _scenario(args, yaw_rate=math.radians(args.yaw_rate), controller=args.kind)
    progress(f"codegen: generating the {args.kind} C controller and a {args.steps}-step replay run into {out}")
    out = generate_controller(model, sc, out, steps=args.steps, build_dir=args.build_dir, target=args.target,
                              mex=args.mex)
    return _codegen_done(args, out, build_controller, "controller")


def cmd_bench(args) -> int:
    from ..studies.bench import bench_allocation

    model = _model(args)
    res = {"allocation": bench_allocation(model, n_cases=args.cases, repeats=args.repeats, progress=progress)}
    if not args.allocation_only:
        from ..studies.bench_batch import bench_batch, bench_robustness
        from ..studies.bench_loop import bench_closed_loop
        from ..studies.options import RunOptions

        opts = RunOptions(workers=args.workers, progress=progress)
        res["closed_loop"] = bench_closed_loop(model, opts, repeats=args.repeats, montecarlo_runs=args.montecarlo_runs)
        res["batch"] = bench_batch(model, opts, montecarlo_runs=args.montecarlo_runs, dask_runs=args.batch_runs,
                                   dask_repeats=args.batch_repeats)
        if args.speed_runs > 0:
            from ..studies.bench_runs import bench_runs

            res["runs"] = bench_runs(model, opts, runs=args.speed_runs)
        if args.robustness_runs > 0:
            res["robustness"] = bench_robustness(model, opts, runs=args.robustness_runs)
    emit(args, res, lambda r: text.bench_text(r, args.repeats))
    return 0


def cmd_simulate(args) -> int:
    from ..allocation.trim import default_disturbed_yaw_rate
    from ..studies.circle import circle, disturbed_circle
    from ..studies.texts import summary_text

    if args.maneuver == "circle" and args.yaw_rate is None:
        raise ValueError("simulate circle needs --yaw-rate DEG")
    if args.maneuver == "circle":
        out = Path(args.out or f"runs/circle_{args.yaw_rate:g}_{args.controller}")
    else:
        out = Path(args.out or "runs/disturbed_circle")
    _check_out(out)
    _check_build(args)
    model = _model(args)
    opts = _run_options(args, out)
    if args.maneuver == "circle":
        sc = _scenario(args, controller=args.controller, yaw_rate=math.radians(args.yaw_rate),
                       duration=args.duration or presets.CIRCLE_DURATION_S, disturbance=args.disturbance)
        _check_duration(model, sc)
        checks.warn_above_steady_max(model, args.yaw_rate)
        res = circle(model, sc, opts, backend=args.backend)
        emit(args, res.summary, lambda s: summary_text(s, f"wrote {out}", res.stopped))
        return 0 if not res.stopped else 1
    base = _scenario(args, disturbance=args.disturbance)
    _check_duration(model, presets.disturbed_scenario(base, 0.0, args.duration))
    if args.yaw_rate is not None:
        y = math.radians(args.yaw_rate)
    else:
        progress("disturbed-circle: the maximum steady yaw rate (trim NLP)")
        y = default_disturbed_yaw_rate(model)
    sc = presets.disturbed_scenario(base, y, args.duration)
    r = disturbed_circle(model, sc, opts, backend=args.backend)
    emit(args, r["summary"], lambda s: text.disturbed_text(s, out, math.degrees(y), sc.disturbance))
    return 0


def cmd_sweep(args) -> int:
    from ..studies.sweep import sweep
    from ..studies.texts import sweep_text, wall_text

    out = _study_out(args)
    model = _model(args)
    sc = _scenario(args, duration=args.duration)
    _check_duration(model, sc)
    r = sweep(model, sc, _run_options(args, out), yaw_rates_deg=args.yaw_rates, pid_rates_deg=args.pid_rates,
              backend=args.backend)
    emit(args, r["rows"], lambda rows: sweep_text(rows, out) + "\n    " + wall_text(r, "cases"))
    return 1 if any("error" in row for row in r["rows"]) else 0


def cmd_montecarlo(args) -> int:
    from ..studies.montecarlo import montecarlo
    from ..studies.texts import montecarlo_text

    out = _study_out(args)
    if args.backend != "fast":
        raise ValueError("--backend: the Monte Carlo runs on the fast path only")
    model = _model(args)
    sc = presets.montecarlo_scenario(_scenario(args), model.params.V, path_file=args.path_file,
                                     noise_deg_s=args.noise_deg_s, duration=args.duration,
                                     controller=args.controller)
    _check_duration(model, sc)
    summ = montecarlo(model, sc, _run_options(args, out), runs=args.runs, seed=args.seed)
    emit(args, summ, lambda s: montecarlo_text(s, out))
    return 0 if summ["complete"] else 1


def cmd_robustness(args) -> int:
    from ..studies import robustness as rb
    from ..studies.texts import robustness_text
    from ..studies.uncertainty import load_uncertainty

    out = _study_out(args)
    entry = load_maneuvers()[args.maneuver]
    if entry.kind == "path" and args.yaw_rate is not None:
        raise ValueError(f"--yaw-rate applies to --maneuver circle or disturbed-circle, not to {args.maneuver}")
    model = _model(args)
    unc = load_uncertainty(args.uncertainty, params=model.params)
    criteria = unc.criteria
    if args.max_cross_track is not None:
        criteria = dataclasses.replace(criteria, max_cross_track_m=args.max_cross_track,
                                       sources=criteria.sources | {"max_cross_track_m": "--max-cross-track"})
    if entry.kind != "path" and entry.yaw_rate is None and args.yaw_rate is None:
        progress("robustness: the maximum steady yaw rate (trim NLP)")
    sc = rb.robustness_scenario(model, _scenario(args), args.maneuver, args.yaw_rate, args.duration,
                                controller=args.controller)
    _check_duration(model, sc)
    study = rb.RobustnessStudy(unc, runs=args.runs, seed=args.seed, sampler=args.sampler,
                               known=args.controller_knows_vehicle, criteria=criteria, maneuver=args.maneuver)
    summ = rb.robustness(model, sc, _run_options(args, out), study)
    emit(args, summ, lambda s: robustness_text(s, out))
    return 0 if summ["complete"] else 1


def cmd_reproduce(args) -> int:
    from ..studies.reproduce import reproduce

    out = _study_out(args)
    report = reproduce(args.model, args.scenario, _run_options(args, out), runs=args.runs)
    emit(args, report, lambda r: (out / "report.md").read_text())
    return 0


def cmd_report(args) -> int:
    from ..studies.lock import holder
    from ..studies.summary import study_summary

    try:  # read-only, without the lock: only whole, checksummed lines are read
        d = study_summary(args.folder)
    except (KeyError, TypeError, IndexError, AttributeError) as exc:  # a row of the right form, not of its study
        raise ValueError(f"{args.folder}: its rows are not those of its study ({type(exc).__name__}: "
                         f"{str(exc)[:120]})") from None
    who = holder(args.folder)
    d["being_written_by"] = who
    if who:  # the line being written is not damage
        d["problems"] = [p for p in d.get("problems", []) if "(the last): cut short" not in p]
    for msg in ([f"{args.folder}: being written by pid {who['pid']} on {who.get('host')}: the runs finished so far"]
                if who else []) + d.get("problems", []):
        progress(msg)
    emit(args, d, text.report_text)
    return 0


COMMANDS = {
    "export": data_commands.cmd_export,
    "plot": data_commands.cmd_plot,
    "params": cmd_params,
    "trim": cmd_trim,
    "max-yaw-rate": cmd_max_yaw_rate,
    "envelope": cmd_envelope,
    "sensitivity": cmd_sensitivity,
    "calibrate": cmd_calibrate,
    "codegen": cmd_codegen,
    "simulate": cmd_simulate,
    "sweep": cmd_sweep,
    "montecarlo": cmd_montecarlo,
    "robustness": cmd_robustness,
    "reproduce": cmd_reproduce,
    "report": cmd_report,
    "bench": cmd_bench,
}


def command(name: str):
    """The function of a command: :data:`COMMANDS`', else the one its study registry entry names (``run``)."""
    if name in COMMANDS:
        return COMMANDS[name]
    e = next(e for e in study_commands() if e.command == name)
    if e.run is None:  # a registry entry with a command needs a function to run it
        raise RuntimeError(f"study registry: {e.name!r} offers the command {name!r} but names no run function")
    return resolve(e.run)
