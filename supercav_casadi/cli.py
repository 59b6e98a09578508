"""Command line: ``supercav <command>`` (also ``python -m supercav_casadi``).

Every command that reads a vehicle takes ``--model FILE`` (default
``models/yang2023.toml``) and ``--json`` for machine-readable output. A bad
parameter file exits with status 2 and one line naming the file and key.
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["main"]


def _model_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", metavar="FILE", default=None, help="vehicle TOML file (default: models/yang2023.toml)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _cmd_params(args) -> int:
    from .model import VehicleModel

    model = VehicleModel.from_file(args.model)
    d = model.derived()
    d["planing_onset_sway_m_s"] = model.planing_onset_sway()
    d["model_file"] = str(model.params.source)
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    print(f"model: {d['model_file']}")
    for k, v in d.items():
        if k == "model_file":
            continue
        if isinstance(v, dict):
            print(f"{k}:")
            for kk, vv in v.items():
                print(f"    {kk:<12s} {vv:.6g}")
        else:
            print(f"{k:<32s} {v:.6g}")
    return 0


def _progress(msg) -> None:
    print(msg, file=sys.stderr, flush=True)


def _cmd_trim(args) -> int:
    import math

    from .allocation.trim import TurnTrim
    from .model import VehicleModel

    model = VehicleModel.from_file(args.model)
    if not math.isfinite(args.yaw_rate):
        raise ValueError(f"--yaw-rate must be a finite number of deg/s, got {args.yaw_rate}")
    res = TurnTrim(model, t=args.time).solve(math.radians(args.yaw_rate))
    d = res.as_dict()
    d["yaw_rate_deg_s"] = float(args.yaw_rate)  # as asked, not round-tripped through radians
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        print(f"steady level turn at {d['yaw_rate_deg_s']:.3f} deg/s: {'feasible' if d['feasible'] else 'NOT feasible'}"
              f" ({d['status']})")
        for k, v in d["deflections_deg"].items():
            print(f"    {k:<12s} {v:9.4f} deg")
        print("    fin efficiency " + "  ".join(f"{k}={v:.4f}" for k, v in d["fin_efficiency"].items()))
        print(f"    thrust {d['thrust_N']:.2f} N, roll moment {d['roll_moment_Nm']:.2e} N m, "
              f"max residual {d['max_equation_residual']:.2e}, transom clearance {d['transom_clearance_m']*1e3:.3f} mm"
              f"{' (PLANING)' if d['planing'] else ''}")
    return 0 if res.feasible else 1


def _cmd_max_yaw_rate(args) -> int:
    from .allocation.trim import max_yaw_rate
    from .model import VehicleModel

    model = VehicleModel.from_file(args.model)
    res = max_yaw_rate(model, t=args.time, check=not args.no_check)
    d = res.as_dict(model.params.V)
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        print(f"max steady yaw rate {d['max_yaw_rate_deg_s']:.3f} deg/s (bisection {d['bisection_deg_s']:.3f}), "
              f"turn radius {d['turn_radius_m']:.2f} m; binding: {', '.join(d['binding']) or 'none'}")
    return 0 if res.trim.feasible else 1


def _cmd_envelope(args) -> int:
    import math
    from pathlib import Path

    from .model import VehicleModel
    from .plotting.envelope import plot_envelope
    from .studies.envelope import envelope, write_envelope_csv

    model = VehicleModel.from_file(args.model)
    p = model.params
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = envelope(p, progress=lambda i, n, r: _progress(
        f"[{i}/{n}] {r['axis']}={r['value']:g}: {r['max_yaw_rate_deg_s']:.2f} deg/s"))
    csv_path = write_envelope_csv(rows, out / "envelope.csv")
    pngs = plot_envelope(rows, out, defaults={"fin_limit_deg": math.degrees(p.delta_r_max), "speed_m_s": p.V,
                                              "sigma": p.sigma})
    summary = {"csv": str(csv_path), "figures": [str(x) for x in pngs], "rows": rows}
    (out / "envelope.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {csv_path} and {', '.join(map(str, pngs))}")
    return 0


def _cmd_codegen(args) -> int:
    from .codegen.allocator import build_allocator, find_c_compiler, generate_allocator
    from .model import VehicleModel

    model = VehicleModel.from_file(args.model)
    if args.controller:
        import math

        from .codegen.controller import build_controller, generate_controller
        from .simulation.scenario import load_scenario

        if args.target != "host":
            raise ValueError("--controller writes the host build (its Makefile); --target cortex-m7 is the allocator's")
        if not math.isfinite(args.yaw_rate):
            raise ValueError(f"--yaw-rate must be a finite number of deg/s, got {args.yaw_rate}")
        sc = load_scenario(args.scenario, yaw_rate=math.radians(args.yaw_rate))
        out = generate_controller(model, sc, args.out, steps=args.steps)
        msg = {"out": str(out), "files": sorted(p.name for p in out.iterdir() if not p.name.startswith("."))}
        if args.build:
            if find_c_compiler() is None:
                raise ValueError("--build needs a C compiler (gcc or cc) on PATH")
            build_controller(out)
            msg["built"] = True
        print(json.dumps(msg, indent=2) if args.json else f"wrote the C controller to {out}: {', '.join(msg['files'])}")
        return 0
    out = generate_allocator(model, args.out, max_iter=args.max_iter, n_cases=args.cases, target=args.target)
    msg = {"out": str(out), "files": sorted(p.name for p in out.iterdir() if not p.name.startswith("."))}
    if args.build:
        if find_c_compiler() is None:
            raise ValueError("--build needs a C compiler (gcc or cc) on PATH")
        build_allocator(out)
        msg["built"] = True
    print(json.dumps(msg, indent=2) if args.json else f"wrote the C allocator to {out}: {', '.join(msg['files'])}")
    return 0


def _cmd_bench(args) -> int:
    from .model import VehicleModel
    from .studies.bench import bench_allocation

    model = VehicleModel.from_file(args.model)
    res = {"allocation": bench_allocation(model, n_cases=args.cases, repeats=args.repeats, progress=_progress)}
    if not args.allocation_only:
        from .studies.bench import bench_closed_loop

        res["closed_loop"] = bench_closed_loop(model, repeats=args.repeats, montecarlo_runs=args.montecarlo_runs,
                                               workers=args.workers, progress=_progress)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        a = res["allocation"]
        print(f"allocation, {a['cases']} cases x {a['repeats']} repeats (us per solve):")
        print(f"  {'path':<28s} {'median':>10s} {'p99':>10s}")
        for k in ("ipopt", "generated_c_python", "generated_c_loop"):
            print(f"  {k:<28s} {a[k]['median_us']:10.2f} {a[k]['p99_us']:10.2f}")
        print(f"  ratio ipopt / C via Python: {a['ratio_ipopt_over_c_python']:.1f}x, "
              f"ipopt / C loop: {a['ratio_ipopt_over_c_loop']:.1f}x")
        cla = a.get("generated_c_loop_closed_loop")
        if cla:
            print(f"  C loop on {cla['cases']} closed-loop cases (us; all calls / fastest per case):")
            for k, lab in (("cl_converged", "converged mode"), ("cl_rti", f"real time ({cla['rti_iter']} it)")):
                f = cla[k + "_fastest"]
                print(f"    {lab:<24s} median {cla[k]['median_us']:7.2f}  p99.9 {cla[k]['p999_us']:8.2f}"
                      f"   / median {f['median_us']:6.2f}  p99.9 {f['p999_us']:6.2f}  max {f['max_us']:6.2f}")
        c = res.get("closed_loop")
        if c:
            print(f"closed loop ({c['maneuver']}), us per control step (median of {args.repeats}):")
            print(f"  ipopt path (Python-stepped)   {c['ipopt_us_per_step']['median']:10.1f}")
            print(f"  fast path (compiled mapaccum) {c['fast_us_per_step']['median']:10.1f}"
                  f"   ratio {c['ratio_ipopt_over_fast']:.0f}x")
            for k, v in c.get("fast_allocators_us_per_step", {}).items():
                print(f"    allocation {k:<10s} wall {v['median']:7.2f} (min {v['min']:6.2f}), cpu {v['cpu_median']:7.2f}"
                      f" us/step; max deflection diff to converged {v['max_delta_diff_vs_converged_rad']:.2e} rad")
            if "montecarlo" in c:
                mc = c["montecarlo"]
                print(f"  Monte Carlo: {mc['runs']} runs on {mc['workers']} workers in {mc['wall_time_s']:.1f} s")
    return 0


def _scenario(args, **kw):
    from .simulation.scenario import load_scenario

    if getattr(args, "disturbance_units", None):
        kw["disturbance_units"] = args.disturbance_units
    return load_scenario(args.scenario, **kw)


def _check_duration(d):
    import math

    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"--duration must be a positive number of seconds, got {d}")


def _print_summary(summary: dict, title: str) -> None:
    print(title)
    for k, v in summary.items():
        if isinstance(v, float):
            print(f"    {k:<28s} {v:.6g}")
        elif not isinstance(v, (dict, list)):
            print(f"    {k:<28s} {v}")


def _cmd_simulate(args) -> int:
    import math
    from pathlib import Path

    from .model import VehicleModel
    from .studies import simstudies

    model = VehicleModel.from_file(args.model)
    if args.duration is not None:
        _check_duration(args.duration)
    if args.maneuver == "circle":
        if args.yaw_rate is None:
            raise ValueError("simulate circle needs --yaw-rate DEG")
        sc = _scenario(args, controller=args.controller, yaw_rate=math.radians(args.yaw_rate),
                       duration=args.duration or 20.0, disturbance=args.disturbance)
        out = Path(args.out or f"runs/circle_{args.yaw_rate:g}_{args.controller}")
        res = simstudies.circle(model, sc, out, path=args.path, figures=not args.no_figures, build_dir=args.build_dir,
                                quiet=args.json)
        if args.json:
            print(json.dumps(simstudies._jsonable(res.summary), indent=2))
        else:
            _print_summary(res.summary, f"wrote {out}")
            if res.stopped:
                print(f"    STOPPED: {res.stopped}")
        return 0 if not res.stopped else 1
    # disturbed circle
    y = math.radians(args.yaw_rate) if args.yaw_rate is not None else simstudies.default_disturbed_yaw_rate(model)
    sc = _scenario(args, yaw_rate=y, duration=args.duration or 30.0,
                   disturbance=args.disturbance if args.disturbance != "none" else "paper")
    out = Path(args.out or "runs/disturbed_circle")
    r = simstudies.disturbed_circle(model, sc, out, path=args.path, figures=not args.no_figures,
                                    build_dir=args.build_dir, quiet=args.json)
    summ = r["summary"]
    if args.json:
        print(json.dumps(simstudies._jsonable(summ), indent=2))
    else:
        print(f"wrote {out}: yaw rate {math.degrees(y):g} deg/s, disturbance {sc.disturbance}")
        for k in ("rbfnn", "smc"):
            print(f"    {k:<6s} largest deviation {summ[k]['max_cross_track_m']:.4f} m "
                  f"(paper {summ['paper'][k + '_max_deviation_m']} m)")
    return 0


def _cmd_sweep(args) -> int:
    from pathlib import Path

    from .model import VehicleModel
    from .studies import simstudies

    model = VehicleModel.from_file(args.model)
    _check_duration(args.duration)
    sc = _scenario(args, duration=args.duration)
    out = Path(args.out or "runs/sweep")
    r = simstudies.sweep(model, sc, out, yaw_rates_deg=args.yaw_rates, pid_rates_deg=args.pid_rates, path=args.path,
                         figures=not args.no_figures, build_dir=args.build_dir, quiet=args.json)
    if args.json:
        print(json.dumps(simstudies._jsonable(r["rows"]), indent=2))
    else:
        print(f"wrote {out}")
        for row in r["rows"]:
            if "error" in row:
                print(f"    {row['controller']:<6s} {row['yaw_rate_deg_s']:>5g} deg/s: ERROR {row['error']}")
                continue
            print(f"    {row['controller']:<6s} {row['yaw_rate_deg_s']:>5g} deg/s: final {row['final_yaw_rate_deg_s']:8.3f}"
                  f" deg/s, planing {100 * row['planing_time_fraction']:5.1f} % of the time, allocation failures "
                  f"{row['allocation_failures']}{'  STOPPED' if row['stopped'] else ''}")
    return 0


def _cmd_montecarlo(args) -> int:
    import math
    from pathlib import Path

    from .model import VehicleModel
    from .params import MODELS_DIR
    from .studies import simstudies

    model = VehicleModel.from_file(args.model)
    if args.runs < 1:
        raise ValueError("--runs must be >= 1")
    path_file = args.path_file or str(MODELS_DIR / "paths" / "section43.toml")
    from .guidance.path import load_path

    length = load_path(path_file).length
    sc = _scenario(args, guidance="los", path_file=path_file, duration=args.duration or length / model.params.V,
                   disturbance="dq1", noise_q=math.radians(args.noise_deg_s))
    out = Path(args.out or "runs/montecarlo")
    summ = simstudies.montecarlo(model, sc, out, runs=args.runs, workers=args.workers, seed=args.seed,
                                 figures=not args.no_figures, build_dir=args.build_dir, quiet=args.json)
    if args.json:
        print(json.dumps(simstudies._jsonable(summ), indent=2))
    else:
        print(f"wrote {out}: {summ['runs']} runs, mean max cross-track {summ['mean_max_cross_track_m']:.4f} m "
              f"(paper 2.1938), mean RMSE {summ['mean_rmse_cross_track_m']:.4f} m (paper 1.0635), "
              f"{summ['wall_time_s']:.1f} s")
    return 0 if summ["complete"] else 1


def _cmd_reproduce(args) -> int:
    from pathlib import Path

    from .studies.reproduce import reproduce

    out = Path(args.out)
    report = reproduce(args.model, args.scenario, out, runs=args.runs, workers=args.workers,
                       build_dir=args.build_dir, quiet=args.json)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print((out / "report.md").read_text())
    return 0


def _cmd_sensitivity(args) -> int:
    from .allocation.sensitivity import SENSITIVITY_PARAMETERS, format_sensitivity_table, sensitivity_table
    from .params import load_params

    d = sensitivity_table(load_params(args.model), names=tuple(args.params or SENSITIVITY_PARAMETERS), fd=args.fd)
    print(json.dumps(d, indent=2) if args.json else format_sensitivity_table(d))
    return 0


def _cmd_calibrate(args) -> int:
    from .params import load_params
    from .studies.calibrate import calibrate, from_shown, write_calibration

    d = calibrate(load_params(args.model), args.param, args.target_yaw_rate,
                  lo=from_shown(args.param, args.low), hi=from_shown(args.param, args.high))
    if args.write:
        d["written"] = str(write_calibration(d, args.write, base=args.model))
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        print(f"{d['parameter']} = {d['value_shown']:.6f} {d['unit_shown']} gives a maximum steady yaw rate of "
              f"{d['achieved_deg_s']:.6f} deg/s (target {d['target_deg_s']:g}; {d['iterations']} Newton/bisection "
              f"iterations; +-{d['numerical_uncertainty_shown']:.1e} {d['unit_shown']}); binding: "
              f"{', '.join(d['binding'])}" + (f"; wrote {d['written']}" if "written" in d else ""))
    return 0


def _sim_common(p):
    _model_arg(p)
    p.add_argument("--scenario", metavar="FILE", default=None, help="gains and settings (default models/scenarios/paper.toml)")
    p.add_argument("--out", metavar="DIR", default=None)
    p.add_argument("--path", choices=("fast", "ipopt", "fast-vm"), default="fast",
                   help="fast: compiled step with the generated SQP allocator; ipopt: the Python-stepped reference")
    p.add_argument("--build-dir", metavar="DIR", default=None, help="where the fast path compiles (default build/closed_loop)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--disturbance-units", choices=("force", "acceleration"), default=None,
                   help="read the paper's disturbance numbers as N, N m (default) or as m/s^2, rad/s^2")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="supercav", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_params = sub.add_parser("params", help="print the derived quantities of a vehicle file")
    _model_arg(p_params)
    p_params.set_defaults(func=_cmd_params)

    p_trim = sub.add_parser("trim", help="steady level-turn trim at a yaw rate")
    p_trim.add_argument("--yaw-rate", type=float, required=True, metavar="DEG", help="yaw rate [deg/s]")
    p_trim.add_argument("--time", type=float, default=0.0, metavar="S", help="time for the mass m0 + mdot t [s]")
    _model_arg(p_trim)
    p_trim.set_defaults(func=_cmd_trim)

    p_max = sub.add_parser("max-yaw-rate", help="largest yaw rate with a trim within the bounds, no planing")
    p_max.add_argument("--time", type=float, default=0.0, metavar="S")
    p_max.add_argument("--no-check", action="store_true", help="skip the bisection cross-check")
    _model_arg(p_max)
    p_max.set_defaults(func=_cmd_max_yaw_rate)

    p_env = sub.add_parser("envelope", help="max yaw rate vs fin limit, speed and cavitation number (CSV, PNG)")
    p_env.add_argument("--out", default="runs/envelope", metavar="DIR")
    _model_arg(p_env)
    p_env.set_defaults(func=_cmd_envelope)

    p_sens = sub.add_parser("sensitivity", help="exact d(max yaw rate)/d(parameter): which parameter limits the turn")
    p_sens.add_argument("--params", nargs="+", default=None, metavar="NAME", help="default: all vehicle parameters")
    p_sens.add_argument("--fd", action="store_true", help="also central finite differences (rebuilt models)")
    _model_arg(p_sens)
    p_sens.set_defaults(func=_cmd_sensitivity)

    p_cal = sub.add_parser("calibrate", help="value of one parameter at which the max steady yaw rate is a target")
    p_cal.add_argument("--param", required=True, metavar="NAME", help="e.g. delta_r_max, delta_f_max, sigma, C_x0, m0")
    p_cal.add_argument("--target-yaw-rate", type=float, required=True, metavar="DEG", help="target [deg/s]")
    p_cal.add_argument("--low", type=float, default=None, help="search range low end (deg for limits, else SI)")
    p_cal.add_argument("--high", type=float, default=None, help="search range high end")
    p_cal.add_argument("--write", metavar="FILE", default=None, help="write the model file with the calibrated value")
    _model_arg(p_cal)
    p_cal.set_defaults(func=_cmd_calibrate)

    p_cg = sub.add_parser("codegen", help="write the self-contained C allocator (or, --controller, the whole controller)")
    p_cg.add_argument("--out", required=True, metavar="DIR")
    p_cg.add_argument("--max-iter", type=int, default=40, help="SQP iteration bound")
    p_cg.add_argument("--target", choices=("host", "cortex-m7"), default="host",
                      help="which Makefile to write: host (gcc, tests) or cortex-m7 (arm-none-eabi, newlib-nano)")
    p_cg.add_argument("--cases", type=int, default=200, help="reference cases for the C test program")
    p_cg.add_argument("--build", action="store_true", help="also run make")
    p_cg.add_argument("--controller", action="store_true",
                      help="write the whole controller (guidance, control laws, adaptation, allocation) as one C "
                           "function instead of the allocator alone")
    p_cg.add_argument("--scenario", metavar="FILE", default=None, help="--controller: scenario TOML (gains, dt)")
    p_cg.add_argument("--yaw-rate", type=float, default=20.0, metavar="DEG",
                      help="--controller: commanded yaw rate of the recorded replay run (default 20)")
    p_cg.add_argument("--steps", type=int, default=2000, help="--controller: steps of the replay run")
    _model_arg(p_cg)
    p_cg.set_defaults(func=_cmd_codegen)

    p_sim = sub.add_parser("simulate", help="closed-loop simulations: circle, disturbed-circle")
    p_sim.add_argument("maneuver", choices=("circle", "disturbed-circle"))
    p_sim.add_argument("--yaw-rate", type=float, metavar="DEG", default=None)
    p_sim.add_argument("--duration", type=float, metavar="S", default=None)
    p_sim.add_argument("--controller", choices=("rbfnn", "smc", "pid"), default="rbfnn")
    p_sim.add_argument("--disturbance", choices=("none", "paper", "dq1"), default="none")
    _sim_common(p_sim)
    p_sim.set_defaults(func=_cmd_simulate)

    p_sw = sub.add_parser("sweep", help="Section 4.1: steady turns at several yaw rates, and the PID comparison")
    p_sw.add_argument("--yaw-rates", type=float, nargs="+", default=[10, 20, 30, 35, 40], metavar="DEG")
    p_sw.add_argument("--pid-rates", type=float, nargs="+", default=[10, 20, 30, 35], metavar="DEG")
    p_sw.add_argument("--duration", type=float, default=20.0, metavar="S")
    _sim_common(p_sw)
    p_sw.set_defaults(func=_cmd_sweep)

    p_mc = sub.add_parser("montecarlo", help="Section 4.3: path following, D_q1 and yaw-rate noise, many seeds")
    p_mc.add_argument("--runs", type=int, default=50)
    p_mc.add_argument("--workers", type=int, default=None)
    p_mc.add_argument("--seed", type=int, default=0)
    p_mc.add_argument("--path-file", default=None, metavar="FILE", help="default models/paths/section43.toml")
    p_mc.add_argument("--noise-deg-s", type=float, default=0.25)
    p_mc.add_argument("--duration", type=float, default=None, metavar="S", help="default: path length / V")
    _sim_common(p_mc)
    p_mc.set_defaults(func=_cmd_montecarlo)

    p_rep = sub.add_parser("reproduce", help="all studies into one folder with a table of ours beside the paper's")
    _model_arg(p_rep)
    p_rep.add_argument("--scenario", metavar="FILE", default=None)
    p_rep.add_argument("--out", required=True, metavar="DIR")
    p_rep.add_argument("--runs", type=int, default=50)
    p_rep.add_argument("--workers", type=int, default=None)
    p_rep.add_argument("--build-dir", metavar="DIR", default=None)
    p_rep.set_defaults(func=_cmd_reproduce)

    p_b = sub.add_parser("bench", help="benchmarks (medians over repeated runs, paths side by side)")
    p_b.add_argument("--cases", type=int, default=200)
    p_b.add_argument("--repeats", type=int, default=5)
    p_b.add_argument("--allocation-only", action="store_true", help="skip the closed-loop part")
    p_b.add_argument("--montecarlo-runs", type=int, default=50, help="0 skips the Monte Carlo timing")
    p_b.add_argument("--workers", type=int, default=None)
    _model_arg(p_b)
    p_b.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"supercav: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a compiler or solver failure, reported without a traceback
        print(f"supercav: failed: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
