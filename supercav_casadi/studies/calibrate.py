"""Calibration: the value of one parameter at which the maximum steady yaw rate
equals a target, and the paper-calibrated rudder limit.

The maximum steady yaw rate Omega_max(p_free) is the optimal value of the
max-yaw-rate NLP (:mod:`supercav_casadi.allocation.trim`); its exact
derivative comes from :mod:`supercav_casadi.allocation.sensitivity`. The
model is built once with the parameter free, so each iteration is one NLP
solve, no rebuild. The search is a safeguarded Newton iteration: the ends of
the parameter's range are evaluated first (a target outside the values found
there and at a few interior points is refused with the range it spans), a
bracket [a, b] with Omega_max - target changing sign is kept, and a Newton
step that leaves the bracket (or meets a zero derivative) is replaced by
bisection. At most ``max_iter`` iterations.

The paper states no deflection limits but reports stable turns below 40 deg/s
and no allocation solution above 42 deg/s. :func:`paper_calibration` finds
the rudder limit that puts the steady maximum at 42 deg/s, and at 40 deg/s for
the lower end of that band; ``models/yang2023_calibrated.toml`` is the
result. :func:`limit_sets_table` gives the trims and the maximum for the
assumed and the calibrated limit sets (for ``reproduce``).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ..allocation.sensitivity import MaxYawRateSensitivity
from ..allocation.trim import TurnTrim
from ..layout import DEFLECTIONS
from ..model import VehicleModel, model_validity
from ..params import VehicleParams, default_model_path, load_params
from ..free_params import FREE_PARAMETERS, params_with
from .runfolder import atomic_write_text

__all__ = ["CALIBRATION_PARAMETERS", "calibrate", "paper_calibration", "calibrated_model_path", "from_shown",
           "write_model_file", "write_calibration", "limit_sets_table", "format_limit_sets_table"]


# parameter -> (low, high) search range in SI, or a factor range of the nominal value ("rel"),
# as declared in FREE_PARAMETERS; an end where the model does not hold is moved inside (see _range)
CALIBRATION_PARAMETERS = {n: f.calibration for n, f in FREE_PARAMETERS.items() if f.calibration is not None}

PAPER_BAND_DEG_S = (40.0, 42.0)  # Section 4.1: stable below 40 deg/s, no allocation solution above 42 deg/s


def calibrated_model_path() -> Path:
    """``models/yang2023_calibrated.toml`` (next to the default vehicle file)."""
    return default_model_path().with_name("yang2023_calibrated.toml")


def _shown(name: str, v: float) -> float:
    return math.degrees(v) if FREE_PARAMETERS[name].unit == "rad" else v


def from_shown(name: str, v: float | None) -> float | None:
    """SI value of a number given in the shown unit (degrees for limits); None stays None."""
    if v is None:
        return None
    if name not in FREE_PARAMETERS:
        raise ValueError(f"unknown parameter {name!r}; parameters: {sorted(CALIBRATION_PARAMETERS)}")
    return math.radians(v) if FREE_PARAMETERS[name].unit == "rad" else float(v)


def _unit(name: str) -> str:
    return "deg" if FREE_PARAMETERS[name].unit == "rad" else FREE_PARAMETERS[name].unit


def _valid(params: VehicleParams, name: str, v: float) -> bool:
    try:
        model_validity(params_with(params, **{name: v}))
    except ValueError:
        return False
    return True


def _inside_validity(params: VehicleParams, name: str, end: float, nominal: float) -> float:
    """``end`` if the model holds there, else the value 1 % of the way from the validity edge to ``nominal``.

    The edge (where the model stops holding between the nominal and ``end``,
    e.g. the C_x0 at which the cavity becomes shorter than the body) is found
    by bisection; the default ranges are generous, and a default range must
    never lead to a refusal by the model.
    """
    if _valid(params, name, end):
        return end
    good, bad = nominal, end
    for _ in range(60):
        mid = 0.5 * (good + bad)
        good, bad = (mid, bad) if _valid(params, name, mid) else (good, mid)
    return good + 0.01 * (nominal - good)


def _range(params: VehicleParams, name: str, lo, hi) -> tuple[float, float]:
    """The search range in SI: the user's ends as given, a default end kept inside the model's validity."""
    if name not in CALIBRATION_PARAMETERS:
        raise ValueError(f"cannot calibrate {name!r}; parameters: {sorted(CALIBRATION_PARAMETERS)}")
    r = CALIBRATION_PARAMETERS[name]
    nominal = float(getattr(params, FREE_PARAMETERS[name].fields[0]))
    if r[0] == "rel":
        r = (r[1] * nominal, r[2] * nominal)
    lo = _inside_validity(params, name, r[0], nominal) if lo is None else float(lo)
    hi = _inside_validity(params, name, r[1], nominal) if hi is None else float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"calibration range of {name} must be finite with low < high, got "
                         f"[{_shown(name, lo):.6g}, {_shown(name, hi):.6g}] {_unit(name)}")
    return lo, hi


def calibrate(params: VehicleParams, name: str, target_deg_s: float, lo: float | None = None,
              hi: float | None = None, tol_deg_s: float = 1e-7, max_iter: int = 40,
              sens: MaxYawRateSensitivity | None = None) -> dict:
    """The value of parameter ``name`` (SI) at which the maximum steady yaw rate is the target.

    Parameters
    ----------
    params : VehicleParams
        The vehicle; every other parameter stays at its value.
    name : str
        One of :data:`CALIBRATION_PARAMETERS`.
    target_deg_s : float
        Target maximum steady yaw rate [deg/s].
    lo, hi : float, optional
        Search range (SI units: rad for limits); default from
        :data:`CALIBRATION_PARAMETERS`, each default end moved inside where
        the model holds (1 % in from the edge) when it lies beyond (C_x0 = 0.5
        gives a cavity shorter than the body).
    tol_deg_s : float
        Stop when |Omega_max - target| is below this [deg/s].
    max_iter : int
        Newton/bisection iterations at most (after the bracket search).

    Returns
    -------
    dict with ``parameter``, ``value`` (SI), ``value_shown`` and ``unit_shown``
    (deg for limits), ``target_deg_s``, ``achieved_deg_s``, ``d_yaw_rate``
    (deg/s per shown unit, at the solution), ``numerical_uncertainty_shown``
    (tolerance / derivative), ``binding``, ``iterations``, ``range_shown``
    and ``history`` (value shown, max yaw rate) of every evaluation.

    Raises
    ------
    ValueError
        Unknown parameter, bad range, a target that is not finite or not
        reachable in the range (the message gives what the range reaches),
        or no convergence within ``max_iter``.
    """
    if not (isinstance(target_deg_s, (int, float)) and math.isfinite(target_deg_s) and target_deg_s > 0):
        raise ValueError(f"target yaw rate must be a positive number of deg/s, got {target_deg_s!r}")
    lo, hi = _range(params, name, lo, hi)
    sens = sens or MaxYawRateSensitivity(params, (name,))
    if sens.names != (name,):
        raise ValueError(f"the sensitivity object has free parameters {sens.names}, need ({name!r},)")
    target = math.radians(target_deg_s)
    unit = _unit(name)
    obj = _Miss(params, name, sens, target)
    tol = math.radians(tol_deg_s)
    grid = list(np.linspace(lo, hi, 9))
    vals = [obj(v) for v in grid]
    a, b = _bracket(grid, vals, tol, target, name, target_deg_s, (lo, hi))
    fa = next(f for v, f in zip(grid, vals) if v == a)[0]
    v, f, d, res, it = _newton_bisection(obj, a, b, fa, tol, max_iter)
    history = obj.history
    k = 180.0 / math.pi if unit == "deg" else 1.0
    return {
        "parameter": name,
        "value": float(v),
        "value_shown": _shown(name, v),
        "unit_shown": unit,
        "target_deg_s": float(target_deg_s),
        "achieved_deg_s": math.degrees(res.yaw_rate),
        "d_yaw_rate": math.degrees(d) / k,
        "numerical_uncertainty_shown": tol_deg_s / abs(math.degrees(d) / k) if d else float("inf"),
        "binding": list(res.binding),
        "elevators_deg": [math.degrees(x) for x in res.trim.delta[4:6]],
        "iterations": it,
        "range_shown": [_shown(name, lo), _shown(name, hi)],
        "history": history,
        "model_file": str(params.source),
    }


class _Miss:
    """The miss of the maximum steady yaw rate at a value of the parameter, with the history of
    every evaluation (value shown, max yaw rate in deg/s; NaN where no steady turn exists)."""

    def __init__(self, params: VehicleParams, name: str, sens: MaxYawRateSensitivity, target: float):
        self.params, self.name, self.sens, self.target = params, name, sens, target
        self.history = []

    def __call__(self, v: float):
        """(Omega_max - target, dOmega/dv, result); Omega_max = 0 where no steady turn exists."""
        name = self.name
        try:
            model_validity(params_with(self.params, **{name: v}))
        except ValueError as exc:
            raise ValueError(f"calibration of {name}: the model refuses {name} = {_shown(name, v):.6g} "
                             f"{_unit(name)} ({exc}); narrow the range") from None
        res = self.sens.solve([v])
        if not res.trim.feasible:
            self.history.append((_shown(name, v), float("nan")))
            return -self.target, 0.0, res
        d = float(self.sens.derivatives(res)["d_yaw_rate"][0])
        self.history.append((_shown(name, v), math.degrees(res.yaw_rate)))
        return res.yaw_rate - self.target, d, res


def _bracket(grid, vals, tol: float, target: float, name: str, target_deg_s: float, rng) -> tuple[float, float]:
    """The first interval of ``grid`` where the miss changes sign (or a point that meets the
    target); ValueError saying what the range reaches when there is none."""
    for (a, fa), (b, fb) in zip(zip(grid, vals), zip(grid[1:], vals[1:])):
        if abs(fa[0]) <= tol:
            return (a, a)
        if fa[0] * fb[0] < 0:
            return (a, b)
    if abs(vals[-1][0]) <= tol:
        return (grid[-1], grid[-1])
    reached = [math.degrees(f[0] + target) for f in vals]
    lo, hi = rng
    raise ValueError(
        f"target {target_deg_s:g} deg/s is not reachable by varying {name} in "
        f"[{_shown(name, lo):.6g}, {_shown(name, hi):.6g}] {_unit(name)}: the maximum steady yaw rate there "
        f"ranges from {min(reached):.4g} to {max(reached):.4g} deg/s (at {len(grid)} points of the range)"
    )


def _newton_bisection(obj: _Miss, a: float, b: float, fa: float, tol: float, max_iter: int):
    """Newton steps on the miss inside the bracket [a, b], a bisection wherever a step would
    leave it; ``(value, miss, derivative, result, iterations)`` at convergence."""
    name, unit = obj.name, _unit(obj.name)
    v = a if a == b else 0.5 * (a + b)
    it = 0
    while True:
        f, d, res = obj(v)
        if abs(f) <= tol:
            return v, f, d, res, it
        it += 1
        if it > max_iter:
            raise ValueError(f"calibration of {name} did not converge in {max_iter} iterations "
                             f"(last {name} = {_shown(name, v):.8g} {unit}, miss {math.degrees(f):.2e} deg/s)")
        if f * fa < 0:
            b = v
        else:
            a, fa = v, f
        step = v - f / d if d != 0.0 else float("nan")
        v = step if (math.isfinite(step) and min(a, b) < step < max(a, b)) else 0.5 * (a + b)


def paper_calibration(params: VehicleParams | None = None, name: str = "delta_r_max") -> dict:
    """The rudder limit (``name``) that puts the steady maximum at 42 deg/s, with the 40-42 band.

    Returns
    -------
    dict with ``value_deg`` (at 42 deg/s), ``band_deg`` (limits for 40 and
    42 deg/s), ``uncertainty_deg`` (the band below the value, 0 above: the
    paper's 42 deg/s is an upper bound of solvability, 40 deg/s a lower bound of
    stability), ``numerical_uncertainty_deg``, ``all_fins_deg`` (the same
    calibration of all four fin limits together) and the two calibrations.
    """
    params = params or load_params()
    sens = MaxYawRateSensitivity(params, (name,))
    lo_band, hi_band = PAPER_BAND_DEG_S
    c42 = calibrate(params, name, hi_band, sens=sens)
    c40 = calibrate(params, name, lo_band, sens=sens)
    fins = calibrate(params, "delta_f_max", hi_band) if name == "delta_r_max" else None
    return {
        "parameter": name,
        "target_deg_s": hi_band,
        "value_deg": c42["value_shown"],
        "band_deg": [c40["value_shown"], c42["value_shown"]],
        "uncertainty_deg": {"minus": c42["value_shown"] - c40["value_shown"], "plus": 0.0},
        "numerical_uncertainty_deg": c42["numerical_uncertainty_shown"],
        "all_fins_deg": None if fins is None else fins["value_shown"],
        "calibration_42": c42,
        "calibration_40": c40,
        "assumptions": "speed V = 75 m/s and every other entry of the model file as assumed there; "
                       "Omega_max is proportional to V, so the limit holds for that speed only",
    }


_ENTRY = r'^(\s*{key}\s*=\s*\{{\s*value\s*=\s*)([^,]+)(,\s*unit\s*=\s*"[^"]*",\s*source\s*=\s*)"([^"]*)"'


def write_model_file(out: str | Path, changes: dict, header: str, base: str | Path | None = None) -> Path:
    """Write a copy of a model file with some entries' value and source replaced.

    ``changes`` maps an entry key (e.g. ``"delta_r_max"``) to ``(value, source)``
    in the file's units (degrees for limits). The result is loaded back and
    validated before it is returned; ``header`` lines become comments on top.
    """
    base = Path(base) if base is not None else default_model_path()
    text = base.read_text()
    for key, (value, source) in changes.items():
        pat = re.compile(_ENTRY.format(key=re.escape(key)), re.M)
        if not pat.search(text):
            raise ValueError(f"{base}: no entry {key!r} to replace")
        text = pat.sub(lambda m: f'{m.group(1)}{value!r}{m.group(3)}"{source}"', text, count=1)
    lines = "".join(f"# {h}\n" if h else "#\n" for h in header.splitlines())
    out = Path(out)
    atomic_write_text(out, lines + "#\n" + text)
    load_params(out)
    return out


def write_calibration(result: dict, out: str | Path, base: str | Path | None = None) -> Path:
    """Write the model file ``base`` with the calibrated entry of :func:`calibrate`'s ``result``.

    Only for a parameter that is one file entry (not ``m0``, which also sets
    rho_b, nor ``delta_f_max``, which sets two limits).
    """
    name = result["parameter"]
    fields_ = FREE_PARAMETERS[name].fields
    if len(fields_) != 1:
        raise ValueError(f"--write: {name} sets {len(fields_)} file entries ({', '.join(fields_)}); "
                         "write them by hand")
    src = (f"calibrated: maximum steady yaw rate {result['target_deg_s']:g} deg/s "
           f"(supercav calibrate --param {name} --target-yaw-rate {result['target_deg_s']:g})")
    header = (f"{name} calibrated so that the maximum steady yaw rate is {result['target_deg_s']:g} deg/s "
              f"(achieved {result['achieved_deg_s']:.6f}); every other entry as in the base file.")
    return write_model_file(out, {fields_[0]: (round(result["value_shown"], 6), src)}, header, base=base)


def limit_sets_table(model_files=None, yaw_rates_deg_s=(0.0, 10.0, 20.0, 30.0, 40.0)) -> dict:
    """Trims and the maximum steady yaw rate for each limit set.

    Parameters
    ----------
    model_files : dict name -> path, optional
        Default: ``{"assumed": models/yang2023.toml, "paper-calibrated":
        models/yang2023_calibrated.toml}``.
    yaw_rates_deg_s : sequence of float

    Returns
    -------
    dict ``{"sets": [...]}``, one per file: ``name``, ``model_file``,
    ``limits_deg``, ``max_yaw_rate_deg_s``, ``turn_radius_m``, ``binding``
    and ``trims`` (``yaw_rate_deg_s``, ``feasible``, ``deflections_deg``,
    ``fin_efficiency``, ``thrust_N``, ``transom_clearance_mm``, ``status``).
    """
    if model_files is None:
        model_files = {"assumed": default_model_path(), "paper-calibrated": calibrated_model_path()}
    sets = []
    for name, path in model_files.items():
        model = VehicleModel.from_file(path)
        p = model.params
        tt = TurnTrim(model)
        mx = tt.solve_max()
        trims = []
        for y in yaw_rates_deg_s:
            r = tt.solve(math.radians(y))
            trims.append({
                "yaw_rate_deg_s": float(y),
                "feasible": bool(r.feasible),
                "deflections_deg": dict(zip(DEFLECTIONS.names, map(math.degrees, r.delta))),
                "fin_efficiency": dict(zip(("r1", "r2", "e3", "e4"), map(float, r.fin_efficiency))),
                "thrust_N": float(r.thrust),
                "transom_clearance_mm": 1e3 * r.transom_clearance,
                "status": r.status,
            })
        sets.append({
            "name": name,
            "model_file": str(path),
            "limits_deg": dict(zip(DEFLECTIONS.names, map(math.degrees, p.deflection_limits))),
            "max_yaw_rate_deg_s": math.degrees(mx.yaw_rate) if mx.trim.feasible else float("nan"),
            "turn_radius_m": p.V / mx.yaw_rate if mx.trim.feasible and mx.yaw_rate > 0 else float("nan"),
            "binding": list(mx.binding),
            "trims": trims,
        })
    return {"sets": sets}


def format_limit_sets_table(d: dict) -> str:
    """Markdown: one table per limit set (deg, mm, N), infeasible trims marked."""
    out = []
    for s in d["sets"]:
        lim = s["limits_deg"]
        out.append(f"**{s['name']}** ({Path(s['model_file']).name}: cavitator ±{lim['delta_psi']:.4g}°/"
                   f"±{lim['delta_theta']:.4g}°, rudders ±{lim['delta_r1']:.6g}°, elevators ±{lim['delta_e3']:.4g}°): "
                   f"max steady yaw rate **{s['max_yaw_rate_deg_s']:.2f} deg/s** (radius {s['turn_radius_m']:.1f} m), "
                   f"bound by {', '.join(s['binding']) or 'nothing'}")
        out.append("")
        out.append("| yaw rate | δ_ψ | δ_θ | δ_r1 | δ_r2 | δ_e3 | δ_e4 | n_r1 | n_r2 | n_e3 | n_e4 | thrust [N] | clearance [mm] |")
        out.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for t in s["trims"]:
            if not t["feasible"]:
                out.append(f"| {t['yaw_rate_deg_s']:g} | — infeasible ({t['status']}) — |")
                continue
            dd = t["deflections_deg"].values()
            ee = t["fin_efficiency"].values()
            out.append(f"| {t['yaw_rate_deg_s']:g} | " + " | ".join(f"{round(v, 3) + 0.0:.3f}" for v in dd) + " | "
                       + " | ".join(f"{v:.4f}" for v in ee) + f" | {t['thrust_N']:.1f} | {t['transom_clearance_mm']:.2f} |")
        out.append("")
    return "\n".join(out)
