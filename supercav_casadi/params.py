"""Vehicle parameters: frozen dataclasses loaded from TOML files in ``models/``.

Every entry of a model file is an inline table ``{value, unit, source}``.
The loader checks each value's unit against the one expected below, converts
degrees to radians, and refuses with a :class:`ValueError` that names the key
and the file:

* an unknown section or key, or a missing one;
* a unit other than the expected one;
* a value of the wrong type, or NaN/inf;
* a value outside its physical range (:data:`PHYSICAL_RANGES`, below): what
  a supercavitating vehicle in water can have, e.g. a speed of 1 to 1500 m/s
  (up to the speed of sound in water), a water density of 500 to 2000
  kg/m^3, gravity of 0.1 to 30 m/s^2, deflection limits of 0.1 to 89.9 deg;
* stations outside the body;
* a mass inconsistent with ``7/9 rho_b pi R_b^2 L_b`` (Table 1) by more
  than 0.5 %.

All quantities are SI (angles in radians once loaded).
"""

from __future__ import annotations

import math
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path

__all__ = [
    "VehicleParams",
    "load_params",
    "default_model_path",
    "MODELS_DIR",
    "PHYSICAL_RANGES",
    "data_file",
]


def _models_dir() -> Path:
    # Package data (supercav_casadi/models, in the repository a link to the
    # top-level models/): found through importlib.resources so a wheel, an
    # sdist install and an editable install all find it from any directory.
    d = resources.files("supercav_casadi") / "models"
    return Path(str(d))


MODELS_DIR = _models_dir()


def data_file(*parts: str) -> Path:
    """Path of a file shipped with the package, e.g. ``data_file("paths", "section43.toml")``."""
    return MODELS_DIR.joinpath(*parts)


def default_model_path() -> Path:
    """Path of the default vehicle file, ``models/yang2023.toml``."""
    return MODELS_DIR / "yang2023.toml"


@dataclass(frozen=True)
class VehicleParams:
    """Parameters of the supercavitating vehicle (SI units, radians).

    Attributes
    ----------
    m0 : float
        Initial vehicle mass [kg] (Table 1).
    mdot : float
        Mass rate from fuel consumption [kg/s] (Table 1), negative.
    L_b : float
        Vehicle length [m].
    R_b : float
        Body radius [m].
    rho_b : float
        Vehicle density [kg/m^3], used by the inertia formulas under eq. (2).
    x_c_frac, x_f_frac, x_p_frac : float
        Body-axis stations of cavitator, fins and transom, as fractions of
        L_b measured from the centre of gravity (positive forward).
    R_n : float
        Cavitator radius [m].
    S_n : float
        Cavitator area [m^2] (Table 1 value, not pi R_n^2).
    C_x0 : float
        Cavitator drag coefficient at zero cavitation number [-].
    S_f : float
        Fin area [m^2].
    L_f : float
        Fin span [m].
    c : float
        Fin chord [m] (kept for completeness; eqs. 15-19 do not use it).
    s : float
        Similarity ratio S of eq. (16) [-].
    sigma : float
        Cavitation number [-], in (0, 1).
    eta : float
        Correction exponent of the cavity profile, eq. (3) [-].
    rho : float
        Water density [kg/m^3].
    nu_k : float
        Kinematic viscosity [m^2/s].
    g : float
        Gravitational acceleration [m/s^2].
    V : float
        Forward speed held by the thrust [m/s].
    delta_psi_max, delta_theta_max, delta_r_max, delta_e_max : float
        Symmetric deflection limits [rad] of the cavitator (yaw, pitch),
        rudders and elevators.
    mass_rate_terms : str
        ``"paper"`` keeps the mdot*(u, v, w) terms of eq. (1); ``"textbook"``
        drops them.
    axis_shift : str
        Reading of eq. (7), the cavity-axis shift (docs/model.md):
        ``"independence"`` places each section where the cavitator laid it
        (trail along the cavitator velocity, arc, drift, lift with the disk
        incidence, opposite to the disk's lift); ``"literal"`` uses eq. (7) as
        printed (its three terms from the body axis, the lift as
        ``+c3 sin(2 beta_c)`` with the flow angle of eq. 11).
    source : str
        The file these parameters came from.
    """

    m0: float
    mdot: float
    L_b: float
    R_b: float
    rho_b: float
    x_c_frac: float
    x_f_frac: float
    x_p_frac: float
    R_n: float
    S_n: float
    C_x0: float
    S_f: float
    L_f: float
    c: float
    s: float
    sigma: float
    eta: float
    rho: float
    nu_k: float
    g: float
    V: float
    delta_psi_max: float
    delta_theta_max: float
    delta_r_max: float
    delta_e_max: float
    mass_rate_terms: str = "paper"
    axis_shift: str = "independence"
    source: str = ""

    # --- derived geometry (pure functions of the fields) ---
    @property
    def x_c(self) -> float:
        """Cavitator station ahead of the CG [m]."""
        return self.x_c_frac * self.L_b

    @property
    def x_f(self) -> float:
        """Fin station (negative: behind the CG) [m]."""
        return self.x_f_frac * self.L_b

    @property
    def x_p(self) -> float:
        """Transom (planing point) station [m]."""
        return self.x_p_frac * self.L_b

    @property
    def tau(self) -> float:
        """Cavity memory delay tau = L_b / V [s] (Section 2.5.1)."""
        return self.L_b / self.V

    @property
    def deflection_limits(self) -> tuple[float, ...]:
        """Upper bounds of the six deflections, in ``DEFLECTIONS`` order [rad]."""
        return (
            self.delta_psi_max,
            self.delta_theta_max,
            self.delta_r_max,
            self.delta_r_max,
            self.delta_e_max,
            self.delta_e_max,
        )

    def replace(self, **changes) -> "VehicleParams":
        """Copy with some fields changed, re-validated."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = set(changes) - set(data)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}")
        data.update(changes)
        new = VehicleParams(**data)
        _validate(new, new.source or "<replace>")
        return new


# Physical range of every number, in the file's unit (deg for the limits):
# what a supercavitating vehicle in water can have. Wide enough for design
# studies (a torpedo-sized body to a large vehicle, any liquid-water
# environment, any speed up to the speed of sound in water), narrow enough
# that every formula of the model stays finite and meaningful.
PHYSICAL_RANGES: dict[str, tuple[float, float]] = {
    "vehicle.m0": (0.01, 1.0e5),  # kg
    "vehicle.mdot": (-1.0e3, 0.0),  # kg/s (a loss)
    "vehicle.L_b": (0.05, 100.0),  # m
    "vehicle.R_b": (1.0e-3, 5.0),  # m
    "vehicle.rho_b": (100.0, 25000.0),  # kg/m^3 (foam-filled shell to tungsten)
    "vehicle.x_c_frac": (-1.0, 1.0),  # of L_b, open interval
    "vehicle.x_f_frac": (-1.0, 1.0),
    "vehicle.x_p_frac": (-1.0, 1.0),
    "cavitator.R_n": (1.0e-4, 5.0),  # m
    "cavitator.S_n": (1.0e-8, 100.0),  # m^2
    "cavitator.C_x0": (0.1, 2.0),  # disk 0.82, cones lower
    "fins.S_f": (1.0e-7, 100.0),  # m^2
    "fins.L_f": (1.0e-3, 10.0),  # m
    "fins.c": (1.0e-4, 10.0),  # m
    "fins.s": (0.01, 100.0),  # -
    "cavity.sigma": (1.0e-4, 0.5),  # supercavitation needs a small sigma
    "cavity.eta": (0.1, 2.0),  # -
    "environment.rho": (500.0, 2000.0),  # kg/m^3, liquids
    "environment.nu_k": (1.0e-8, 1.0e-3),  # m^2/s
    "environment.g": (0.1, 30.0),  # m/s^2
    "flight.V": (1.0, 1500.0),  # m/s, up to the speed of sound in water
    "limits.delta_psi_max": (0.1, 89.9),  # deg
    "limits.delta_theta_max": (0.1, 89.9),
    "limits.delta_r_max": (0.1, 89.9),
    "limits.delta_e_max": (0.1, 89.9),
}

# (section, key) -> (unit, kind). kind is one of
#   "pos": > 0, "nonpos": <= 0 (a mass rate can only be a loss),
#   "frac": in (-1, 1), "unit_interval": in (0, 1), "eta": in (0, 2],
#   "angle": a limit in (0, 90) deg in the file, (0, pi/2) rad once loaded,
#   "choice:<a>|<b>": one of the strings.
_SPEC: dict[tuple[str, str], tuple[str, str]] = {
    ("vehicle", "m0"): ("kg", "pos"),
    ("vehicle", "mdot"): ("kg/s", "nonpos"),
    ("vehicle", "L_b"): ("m", "pos"),
    ("vehicle", "R_b"): ("m", "pos"),
    ("vehicle", "rho_b"): ("kg/m^3", "pos"),
    ("vehicle", "x_c_frac"): ("1", "frac"),
    ("vehicle", "x_f_frac"): ("1", "frac"),
    ("vehicle", "x_p_frac"): ("1", "frac"),
    ("cavitator", "R_n"): ("m", "pos"),
    ("cavitator", "S_n"): ("m^2", "pos"),
    ("cavitator", "C_x0"): ("1", "pos"),
    ("fins", "S_f"): ("m^2", "pos"),
    ("fins", "L_f"): ("m", "pos"),
    ("fins", "c"): ("m", "pos"),
    ("fins", "s"): ("1", "pos"),
    ("cavity", "sigma"): ("1", "unit_interval"),
    ("cavity", "eta"): ("1", "eta"),
    ("environment", "rho"): ("kg/m^3", "pos"),
    ("environment", "nu_k"): ("m^2/s", "pos"),
    ("environment", "g"): ("m/s^2", "pos"),
    ("flight", "V"): ("m/s", "pos"),
    ("limits", "delta_psi_max"): ("deg", "angle"),
    ("limits", "delta_theta_max"): ("deg", "angle"),
    ("limits", "delta_r_max"): ("deg", "angle"),
    ("limits", "delta_e_max"): ("deg", "angle"),
    ("cavity", "axis_shift"): ("", "choice:independence|literal"),
    ("options", "mass_rate_terms"): ("", "choice:paper|textbook"),
}
_FIELD_KEY = {key: f"{sec}.{key}" for sec, key in _SPEC}
_FIELD_KIND = {key: kind for (_, key), (_, kind) in _SPEC.items()}
_UNIT_OF = {f"{sec}.{key}": ("" if unit == "1" else unit) for (sec, key), (unit, _) in _SPEC.items()}
_ENTRY_KEYS = {"value", "unit", "source"}
_MAX_MAGNITUDE = 1e12  # no SI quantity of this vehicle comes near it; keeps every formula finite


def _err(path: str, key: str, msg: str) -> ValueError:
    return ValueError(f"{path}: [{key}] {msg}")


def _check_field(path: str, name: str, value, kind: str, unit_deg: bool = False):
    """Check one value (SI, or degrees for an angle read from a file)."""
    if kind.startswith("choice:"):
        choices = kind.split(":", 1)[1].split("|")
        if not isinstance(value, str) or value not in choices:
            raise _err(path, name, f"value {value!r} must be one of {choices}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(path, name, f"value {value!r} must be a number")
    try:
        value = float(value)
    except OverflowError:
        raise _err(path, name, "value is too large for a float") from None
    if not math.isfinite(value):
        raise _err(path, name, f"value {value!r} must be finite")
    if abs(value) > _MAX_MAGNITUDE:
        raise _err(path, name, f"value {value!r} is physically impossible (|value| > {_MAX_MAGNITUDE:g})")
    if kind == "pos" and not value > 0.0:
        raise _err(path, name, f"value {value} must be > 0")
    if kind == "nonpos" and not value <= 0.0:
        raise _err(path, name, f"value {value} must be <= 0 (mass can only fall)")
    if kind == "frac" and not -1.0 < value < 1.0:
        raise _err(path, name, f"value {value} must lie in (-1, 1) (a station on the body)")
    if kind == "unit_interval" and not 0.0 < value < 1.0:
        raise _err(path, name, f"value {value} must lie in (0, 1)")
    if kind == "eta" and not 0.0 < value <= 2.0:
        raise _err(path, name, f"value {value} must lie in (0, 2]")
    if kind == "angle":
        top = 90.0 if unit_deg else math.pi / 2
        if not 0.0 < value < top:
            shown = value if unit_deg else math.degrees(value)
            raise _err(path, name, f"value {shown} deg must lie in (0, 90) (limits are symmetric: +-value)")
    rng = PHYSICAL_RANGES.get(name)
    if rng is not None:
        lo, hi = rng
        shown = math.degrees(value) if kind == "angle" and not unit_deg else value
        if not lo <= shown <= hi:
            unit = _UNIT_OF.get(name, "")
            raise _err(path, name, f"value {shown:g} {unit} is outside the physical range [{lo:g}, {hi:g}] {unit}"
                       .replace("  ", " "))
    if kind == "angle" and unit_deg:
        value = math.radians(value)
    return value


def _check_value(path: str, name: str, raw, unit_expected: str, kind: str):
    if not isinstance(raw, dict):
        raise _err(path, name, "must be an inline table {value = ..., unit = \"...\", source = \"...\"}")
    extra = set(raw) - _ENTRY_KEYS
    if extra:
        raise _err(path, name, f"unknown field(s) {sorted(extra)}; allowed: value, unit, source")
    for req in ("value", "unit"):
        if req not in raw:
            raise _err(path, name, f"missing field '{req}'")
    unit = raw["unit"]
    if not isinstance(unit, str) or unit != unit_expected:
        raise _err(path, name, f"unit {unit!r} is not the expected {unit_expected!r}")
    if "source" in raw and not isinstance(raw["source"], str):
        raise _err(path, name, "source must be a string")
    return _check_field(path, name, raw["value"], kind, unit_deg=True)


def _validate(p: VehicleParams, path: str) -> None:
    """Every field on its own, then the physically impossible combinations."""
    for f in fields(p):
        if f.name in _FIELD_KIND:
            _check_field(path, _FIELD_KEY[f.name], getattr(p, f.name), _FIELD_KIND[f.name])
    m_geom = 7.0 / 9.0 * p.rho_b * math.pi * p.R_b**2 * p.L_b
    if abs(p.m0 - m_geom) > 5e-3 * m_geom:
        raise _err(
            path,
            "vehicle.m0",
            f"value {p.m0} kg disagrees with 7/9 rho_b pi R_b^2 L_b = {m_geom:.4f} kg "
            "(vehicle.rho_b, vehicle.R_b, vehicle.L_b) by more than 0.5 %",
        )
    if p.R_n >= p.R_b:
        raise _err(path, "cavitator.R_n", f"value {p.R_n} m must be smaller than vehicle.R_b = {p.R_b} m")
    if not p.x_c_frac > 0.0:
        raise _err(path, "vehicle.x_c_frac", "the cavitator must be ahead of the CG (> 0)")
    if not p.x_p_frac < p.x_f_frac < 0.0:
        raise _err(path, "vehicle.x_f_frac", "need x_p_frac < x_f_frac < 0 (fins behind the CG, ahead of the transom)")
    if not math.isclose(p.x_c_frac - p.x_p_frac, 1.0, rel_tol=0.0, abs_tol=1e-6):
        raise _err(
            path,
            "vehicle.x_p_frac",
            f"cavitator-to-transom distance is {p.x_c_frac - p.x_p_frac:.6f} L_b; "
            "the cavity memory tau = L_b/V needs it to be 1 (x_c_frac - x_p_frac = 1)",
        )
    if p.mdot < 0 and p.m0 / -p.mdot < 10.0:
        raise _err(path, "vehicle.mdot", f"burns the whole mass in {p.m0 / -p.mdot:.2f} s (< 10 s)")


def parse_params(data: dict, path: str = "<dict>") -> VehicleParams:
    """Build :class:`VehicleParams` from the parsed TOML mapping.

    Raises
    ------
    ValueError
        With the file and the offending key named.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{path}: top level must be a table")
    sections = {sec for sec, _ in _SPEC}
    for sec in data:
        if sec not in sections:
            raise _err(path, sec, f"unknown section; expected one of {sorted(sections)}")
        if not isinstance(data[sec], dict):
            raise _err(path, sec, "must be a table of entries")
        for key in data[sec]:
            if (sec, key) not in _SPEC:
                known = sorted(k for s, k in _SPEC if s == sec)
                raise _err(path, f"{sec}.{key}", f"unknown key; section [{sec}] takes {known}")
    values: dict[str, object] = {}
    for (sec, key), (unit, kind) in _SPEC.items():
        name = f"{sec}.{key}"
        if sec not in data or key not in data[sec]:
            raise _err(path, name, "missing key")
        values[key] = _check_value(path, name, data[sec][key], unit, kind)
    p = VehicleParams(**values, source=str(path))
    _validate(p, str(path))
    return p


def load_params(path: str | Path | None = None) -> VehicleParams:
    """Load and validate a vehicle file (default ``models/yang2023.toml``).

    Raises
    ------
    ValueError
        For an unreadable or malformed file, or any invalid entry, with the
        file and key named.
    """
    path = Path(path) if path is not None else default_model_path()
    from .inputs import read_input

    raw = read_input(path, "model file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: cannot read model file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: not valid TOML ({type(exc).__name__}: {exc})") from None
    return parse_params(data, str(path))
