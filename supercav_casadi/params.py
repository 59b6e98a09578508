"""Vehicle parameters: frozen dataclasses loaded from TOML files in ``models/``.

Every entry of a model file is an inline table ``{value, unit, source}``.
The file is declared once (:data:`SCHEMA`, through :mod:`.schema`); the loader
checks each value's unit against the declared one, converts degrees to
radians, and refuses with a one-line :class:`ValueError` naming the file, the
table and the key (``models/x.toml: [cavity] sigma: must lie in (0, 1), got 1.5``):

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
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path

from .schema import Key, Schema, SchemaError, Table, check, check_value, file_label, read_toml

__all__ = [
    "VehicleParams",
    "load_params",
    "default_model_path",
    "MODELS_DIR",
    "PHYSICAL_RANGES",
    "SCHEMA",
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
        _validate(new, file_label(new.source or "<replace>"))
        return new


# The vehicle file, declared once. Every entry is an inline table {value, unit, source} whose unit
# must be the one below. Bounds: what is impossible (a negative length, a cavitation number of 1, a
# limit of 90 deg or more); range: what a supercavitating vehicle in water can have, in the file's
# unit -- wide enough for design studies (a torpedo-sized body to a large vehicle, any liquid-water
# environment, any speed up to the speed of sound in water), narrow enough that every formula of the
# model stays finite and meaningful.
_DEG = math.pi / 180.0


def _q(name, unit, doc, range_, **bounds) -> Key:
    return Key(name, "number", doc, unit=unit, range=range_, **bounds)


def _angle(name, doc) -> Key:
    # symmetric limits +-value: the bound is on the value in the file (deg), the field is in rad
    return Key(name, "number", doc, unit="deg", si=_DEG, gt=0.0, lt=90.0, range=(0.1, 89.9))


def _entries(name, keys, doc) -> Table:
    return Table(name, keys, doc, entries=True)


SCHEMA = Schema("model file", (
    _entries("vehicle", (
        _q("m0", "kg", "initial mass (Table 1)", (0.01, 1.0e5), gt=0.0),
        _q("mdot", "kg/s", "mass rate, a loss (Table 1)", (-1.0e3, 0.0), le=0.0),
        _q("L_b", "m", "vehicle length", (0.05, 100.0), gt=0.0),
        _q("R_b", "m", "body radius", (1.0e-3, 5.0), gt=0.0),
        _q("rho_b", "kg/m^3", "vehicle density (foam-filled shell to tungsten)", (100.0, 25000.0), gt=0.0),
        _q("x_c_frac", "1", "cavitator station / L_b from the CG, forward positive", (-1.0, 1.0), gt=-1.0, lt=1.0),
        _q("x_f_frac", "1", "fin station / L_b", (-1.0, 1.0), gt=-1.0, lt=1.0),
        _q("x_p_frac", "1", "transom station / L_b", (-1.0, 1.0), gt=-1.0, lt=1.0),
    ), "body"),
    _entries("cavitator", (
        _q("R_n", "m", "cavitator radius", (1.0e-4, 5.0), gt=0.0),
        _q("S_n", "m^2", "cavitator area (Table 1)", (1.0e-8, 100.0), gt=0.0),
        _q("C_x0", "1", "drag coefficient at sigma = 0 (disk 0.82, cones lower)", (0.1, 2.0), gt=0.0),
    ), "the disk cavitator"),
    _entries("fins", (
        _q("S_f", "m^2", "fin area", (1.0e-7, 100.0), gt=0.0),
        _q("L_f", "m", "fin span", (1.0e-3, 10.0), gt=0.0),
        _q("c", "m", "fin chord", (1.0e-4, 10.0), gt=0.0),
        _q("s", "1", "similarity ratio S of eq. (16)", (0.01, 100.0), gt=0.0),
    ), "the four fins"),
    _entries("cavity", (
        _q("sigma", "1", "cavitation number (supercavitation needs a small one)", (1.0e-4, 0.5), gt=0.0, lt=1.0),
        _q("eta", "1", "correction exponent of the cavity profile, eq. (3)", (0.1, 2.0), gt=0.0, le=2.0),
        Key("axis_shift", "choice", "reading of eq. (7), the cavity-axis shift (docs/model.md)",
            choices=("independence", "literal")),
    ), "the cavity"),
    _entries("environment", (
        _q("rho", "kg/m^3", "water density (liquids)", (500.0, 2000.0), gt=0.0),
        _q("nu_k", "m^2/s", "kinematic viscosity", (1.0e-8, 1.0e-3), gt=0.0),
        _q("g", "m/s^2", "gravitational acceleration", (0.1, 30.0), gt=0.0),
    ), "the water"),
    _entries("flight", (
        _q("V", "m/s", "forward speed held by the thrust, up to the speed of sound in water", (1.0, 1500.0),
           gt=0.0),
    ), "the flight condition"),
    _entries("limits", (
        _angle("delta_psi_max", "cavitator yaw deflection limit"),
        _angle("delta_theta_max", "cavitator pitch deflection limit"),
        _angle("delta_r_max", "rudder deflection limit"),
        _angle("delta_e_max", "elevator deflection limit"),
    ), "symmetric deflection limits"),
    _entries("options", (
        Key("mass_rate_terms", "choice", "'paper' keeps the mdot*(u, v, w) terms of eq. (1), 'textbook' drops them",
            choices=("paper", "textbook")),
    ), "model options"),
))
"""The vehicle file: its tables and keys (:mod:`~supercav_casadi.schema`)."""

#: Physical range of every number, ``"table.key" -> (lo, hi)`` in the file's unit (deg for the
#: limits): a view of :data:`SCHEMA`.
PHYSICAL_RANGES: dict[str, tuple[float, float]] = {
    f"{t.name}.{k.name}": k.range for t in SCHEMA.tables for k in t.keys if k.range is not None}
_TABLE_OF = {k.field: (t, k) for t in SCHEMA.tables for k in t.keys}


def _validate(p: VehicleParams, path: str) -> None:
    """Every field on its own (in the file's unit), then the physically impossible combinations."""
    for f in fields(p):
        if f.name in _TABLE_OF:
            t, k = _TABLE_OF[f.name]
            v = getattr(p, f.name)
            check_value(k, v / k.si if k.si != 1.0 and isinstance(v, (int, float)) else v, path, t.name)
    m_geom = 7.0 / 9.0 * p.rho_b * math.pi * p.R_b**2 * p.L_b
    if abs(p.m0 - m_geom) > 5e-3 * m_geom:
        raise SchemaError(path, "vehicle", "m0",
                          f"{p.m0} kg disagrees with 7/9 rho_b pi R_b^2 L_b = {m_geom:.4f} kg "
                          "([vehicle] rho_b, R_b, L_b) by more than 0.5 %")
    if p.R_n >= p.R_b:
        raise SchemaError(path, "cavitator", "R_n", f"{p.R_n} m must be smaller than [vehicle] R_b = {p.R_b} m")
    if not p.x_c_frac > 0.0:
        raise SchemaError(path, "vehicle", "x_c_frac", f"the cavitator must be ahead of the CG (> 0), got {p.x_c_frac}")
    if not p.x_p_frac < p.x_f_frac < 0.0:
        raise SchemaError(path, "vehicle", "x_f_frac",
                          "need x_p_frac < x_f_frac < 0 (fins behind the CG, ahead of the transom), "
                          f"got x_f_frac = {p.x_f_frac}, x_p_frac = {p.x_p_frac}")
    if not math.isclose(p.x_c_frac - p.x_p_frac, 1.0, rel_tol=0.0, abs_tol=1e-6):
        raise SchemaError(path, "vehicle", "x_p_frac",
                          f"cavitator-to-transom distance is {p.x_c_frac - p.x_p_frac:.6f} L_b; "
                          "the cavity memory tau = L_b/V needs it to be 1 (x_c_frac - x_p_frac = 1)")
    if p.mdot < 0 and p.m0 / -p.mdot < 10.0:
        raise SchemaError(path, "vehicle", "mdot", f"burns the whole mass in {p.m0 / -p.mdot:.2f} s (< 10 s)")


def parse_params(data: dict, path: str = "<dict>") -> VehicleParams:
    """Build :class:`VehicleParams` from the parsed TOML mapping of a vehicle file (:data:`SCHEMA`).

    Raises
    ------
    SchemaError
        A ``ValueError`` of one line naming the file, the table and the key.
    """
    file = file_label(path)
    values = {f: v for tbl in check(SCHEMA, data, file).values() for f, v in tbl.items()}
    p = VehicleParams(**values, source=str(path))
    _validate(p, file)
    return p


def load_params(path: str | Path | None = None) -> VehicleParams:
    """Load and validate a vehicle file (default ``models/yang2023.toml``).

    Raises
    ------
    ValueError
        For an unreadable or malformed file, or any invalid entry, in one line naming the file, the
        table and the key (:class:`~supercav_casadi.schema.SchemaError`).
    """
    path = Path(path) if path is not None else default_model_path()
    data, _ = read_toml(path, "model file")
    return parse_params(data, str(path))
