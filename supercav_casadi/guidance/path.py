"""Planar paths of straight lines and arcs, in the horizontal plane of the earth frame.

Coordinates ``(X, Z) = (x_E, z_E)``. A heading chi gives the direction
``(cos chi, -sin chi)``, the convention of the yaw angle psi (R_y(psi)): chi
grows in a turn to port. The starboard normal is ``(sin chi, cos chi)``. The
cross-track error ``e`` is the signed distance to the path, positive when the
vehicle is to starboard of it.

A path is loaded from a TOML file (``models/paths/*.toml``)::

    start = [0.0, 0.0]           # X, Z [m]
    heading_deg = 0.0
    [[segment]]
    type = "line"
    length = 200.0               # [m]
    [[segment]]
    type = "arc"
    radius = 150.0               # [m]
    angle_deg = 90.0             # > 0 turns to port, < 0 to starboard

Two distance metrics, for two kinds of path at hand:

* :meth:`PlanarPath.distance_to` -- exact, to the lines and arcs themselves
  (the summaries' cross-track errors, with the last segment continued beyond
  the path's end: ``extend_end=True``).
* :func:`distance_to_polyline` -- to the straight chords between samples,
  e.g. ``SimResult.path_xz`` (the path sampled every metre, all that a saved
  run keeps; the figures' deviation). On an arc of radius R sampled every ds
  it is larger than the exact distance outside the arc, smaller inside, by up
  to the sagitta ds**2 / (8 R) (1 mm for R = 126 m, ds = 1 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path as FsPath

import casadi as ca
import numpy as np

from ..inputs import show
from ..schema import Key, Schema, SchemaError, Table, check, check_table, file_label, read_toml

__all__ = ["Segment", "PlanarPath", "load_path", "SCHEMA", "SEGMENT_TABLES", "distance_to_polyline", "first_loop"]


@dataclass(frozen=True)
class Segment:
    """One path segment.

    Attributes
    ----------
    kind : "line" or "arc"
    X0, Z0 : float  start point [m]
    chi0 : float    start heading [rad]
    length : float  arc length [m]
    curvature : float  1/radius [1/m], > 0 to port, 0 for a line
    """

    kind: str
    X0: float
    Z0: float
    chi0: float
    length: float
    curvature: float

    def centre(self) -> tuple[float, float]:
        """Centre of an arc (X, Z): to port of the start for a port turn."""
        k = self.curvature
        return self.X0 - math.sin(self.chi0) / k, self.Z0 - math.cos(self.chi0) / k

    def end(self) -> tuple[float, float, float]:
        """End point and heading (X, Z, chi)."""
        s = self.length
        if self.curvature == 0.0:
            return self.X0 + s * math.cos(self.chi0), self.Z0 - s * math.sin(self.chi0), self.chi0
        k = self.curvature
        chi1 = self.chi0 + k * s
        Xc, Zc = self.centre()
        return Xc + math.sin(chi1) / k, Zc + math.cos(chi1) / k, chi1

    def project(self, X, Z):
        """Along-track distance s, cross-track error e and path heading chi at s.

        Works on floats and CasADi symbols. For an arc, s is measured along
        the arc by the angle about the centre; e > 0 to starboard.
        """
        if self.curvature == 0.0:
            c, sn = math.cos(self.chi0), math.sin(self.chi0)
            dX, dZ = X - self.X0, Z - self.Z0
            return dX * c - dZ * sn, dX * sn + dZ * c, self.chi0 + 0.0 * X
        k = self.curvature
        R = 1.0 / abs(k)
        Xc, Zc = self.centre()
        dX, dZ = X - Xc, Z - Zc
        # angle of the radius vector, in the chi convention: r = (sin chi, cos chi)/k
        sign = 1.0 if k > 0 else -1.0
        ang = ca.atan2(sign * dX, sign * dZ)
        dchi = ang - self.chi0
        dchi = ca.atan2(ca.sin(dchi), ca.cos(dchi))  # wrap to (-pi, pi]
        if abs(self.length * k) > math.pi:
            # long arcs: unwrap relative to the segment middle
            mid = self.chi0 + 0.5 * self.length * k
            dchi = ca.atan2(ca.sin(ang - mid), ca.cos(ang - mid)) + (mid - self.chi0)
        s = dchi / k
        dist = ca.sqrt(dX * dX + dZ * dZ)
        # starboard is outward for a port turn (k > 0), inward for a starboard turn
        e = (dist - R) if k > 0 else (R - dist)
        return s, e, self.chi0 + k * s


class PlanarPath:
    """A sequence of segments with start pose.

    Attributes
    ----------
    segments : list of Segment
    length : float  total length [m]
    name : str
    """

    def __init__(self, segments: list[Segment], name: str = "path"):
        if not segments:
            raise ValueError("a path needs at least one segment")
        self.segments = segments
        self.length = sum(s.length for s in segments)
        self.name = name

    @classmethod
    def from_spec(cls, start, heading, specs, name="path", file: str | None = None) -> "PlanarPath":
        """The path of segment tables ``specs`` (as in a path file, :data:`SEGMENT_TABLES`) from the
        pose ``start`` (X, Z) [m], ``heading`` [rad]; a bad segment is refused as in a file, naming
        ``file`` (default ``name``) and ``segment i`` (counted from 0)."""
        file = file_label(file if file is not None else name)
        X, Z = float(start[0]), float(start[1])
        chi = float(heading)
        segs = []
        for i, sp in enumerate(specs):
            label = f"segment {i}"
            if not isinstance(sp, dict):
                raise SchemaError(file, label, "", f"must be a table, got {show(sp, 60)}")
            kind = sp.get("type")
            if kind not in SEGMENT_TABLES:
                raise SchemaError(file, label, "type", f"must be one of {list(SEGMENT_TABLES)}, got {show(kind, 60)}")
            v = check_table(SEGMENT_TABLES[kind], sp, file, label)
            if kind == "line":
                seg = Segment("line", X, Z, chi, v["length"], 0.0)
            else:
                if v["angle_deg"] == 0.0:
                    raise SchemaError(file, label, "angle_deg",
                                      "must not be 0 (> 0 turns to port, < 0 to starboard), got 0")
                R, ang = v["radius"], math.radians(v["angle_deg"])
                seg = Segment("arc", X, Z, chi, R * abs(ang), math.copysign(1.0 / R, ang))
            segs.append(seg)
            X, Z, chi = seg.end()
        return cls(segs, name)

    @classmethod
    def circle(cls, yaw_rate: float, speed: float, turns: float = 3.0) -> "PlanarPath":
        """Arc from the origin, heading 0, radius V/|Omega| (the circle studies)."""
        R = speed / abs(yaw_rate) if yaw_rate != 0.0 else math.inf
        if not R < MAX_LENGTH_M:  # a radius past the longest path (a denormal yaw rate): straight at sampling
            return cls([Segment("line", 0.0, 0.0, 0.0, speed * 1000.0, 0.0)], "straight")
        k = math.copysign(1.0 / R, yaw_rate)
        # no run flies farther than MAX_LENGTH_M (the fuel ends first): a longer arc only costs samples
        return cls([Segment("arc", 0.0, 0.0, 0.0, min(2 * math.pi * R * turns, MAX_LENGTH_M), k)], "circle")

    def sample(self, ds: float = 1.0) -> np.ndarray:
        """Points (N, 2) along the path every ds metres (for figures)."""
        pts = []
        for seg in self.segments:
            n = max(2, int(math.ceil(seg.length / ds)) + 1)
            for s in np.linspace(0.0, seg.length, n):
                sub = Segment(seg.kind, seg.X0, seg.Z0, seg.chi0, float(s), seg.curvature)
                X, Z, _ = sub.end() if s > 0 else (seg.X0, seg.Z0, seg.chi0)
                pts.append((X, Z))
        return np.array(pts)

    def distance_to(self, X: np.ndarray, Z: np.ndarray, extend_end: bool = False) -> np.ndarray:
        """Unsigned distance of points to the path (exact, segment by segment).

        ``extend_end``: the last segment continues beyond the path's end (a line
        as a half-line, an arc round its circle over half the angle it leaves
        open), as the LOS guidance follows it: a vehicle that has flown past
        the end of the path is then measured by its cross-track error, not by
        how far it has flown beyond the end (the summaries' cross-track
        error). Default: the path stops at its end.
        """
        X = np.ravel(np.asarray(X, float))
        Z = np.ravel(np.asarray(Z, float))
        best = np.full(X.shape, np.inf)
        last = len(self.segments) - 1
        for i, sg in enumerate(self.segments):
            X1, Z1, _ = sg.end()
            beyond = extend_end and i == last
            if sg.curvature == 0.0:
                c, sn = math.cos(sg.chi0), math.sin(sg.chi0)
                dX, dZ = X - sg.X0, Z - sg.Z0
                s = np.clip(dX * c - dZ * sn, 0.0, np.inf if beyond else sg.length)
                d = np.hypot(dX - s * c, dZ + s * sn)
            else:
                k = sg.curvature
                R = 1.0 / abs(k)
                Xc, Zc = sg.centre()
                dX, dZ = X - Xc, Z - Zc
                sign = 1.0 if k > 0 else -1.0
                ang = np.arctan2(sign * dX, sign * dZ)
                sweep = sg.length * abs(k)
                if sweep >= 2 * math.pi - 1e-12:
                    inside = np.ones(X.shape, bool)
                else:
                    rel = np.mod(sign * (ang - sg.chi0), 2 * math.pi)
                    inside = rel <= (sweep + 0.5 * (2 * math.pi - sweep) if beyond else sweep)
                d_arc = np.abs(np.hypot(dX, dZ) - R)
                d_end = np.minimum(np.hypot(X - sg.X0, Z - sg.Z0), np.hypot(X - X1, Z - Z1))
                d = np.where(inside, d_arc, d_end)
            best = np.minimum(best, d)
        return best


#: Most segments a path file may have (each is a branch of the compiled guidance).
MAX_SEGMENTS = 200
#: Largest |start| coordinate [m] and total length [m] of a path file.
MAX_COORD_M = 1e7
MAX_LENGTH_M = 1e6

#: The tables of a segment, by its ``type``.
SEGMENT_TABLES = {
    "line": Table("segment", (
        Key("type", "choice", "the segment's kind", choices=("line",)),
        Key("length", "number", "length of the line", unit="m", gt=0.0),
    ), "a straight line"),
    "arc": Table("segment", (
        Key("type", "choice", "the segment's kind", choices=("arc",)),
        Key("radius", "number", "radius of the arc", unit="m", gt=0.0),
        Key("angle_deg", "number", "angle turned, > 0 to port, < 0 to starboard, not 0", unit="deg"),
    ), "an arc of a circle"),
}

SCHEMA = Schema("path file", (
    Table("", (
        Key("description", "string", "what the path is", default=""),
        Key("start", "numbers", "start point [X, Z]", unit="m", length=2, default=(0.0, 0.0),
            range=(-MAX_COORD_M, MAX_COORD_M)),
        Key("heading_deg", "number", "start heading chi", unit="deg", default=0.0,
            range=(-MAX_COORD_M, MAX_COORD_M)),
    ), "the start pose"),
), extra=("segment",))
"""The path file: its top-level keys, and ``[[segment]]`` (:data:`SEGMENT_TABLES`) checked by
:meth:`PlanarPath.from_spec`."""


def load_path(path: str | FsPath) -> PlanarPath:
    """Load a path TOML file (see module docstring, :data:`SCHEMA`); a one-line ValueError naming the
    file, the table and the key on bad input."""
    data, _ = read_toml(path, "path file")
    path = FsPath(path)
    file = file_label(path)
    top = check(SCHEMA, data, file)[""]
    specs = data.get("segment")
    if not isinstance(specs, list) or not specs:
        raise SchemaError(file, "", "segment", "must be a non-empty array of tables ([[segment]]), got "
                          f"{show(specs, 60)}")
    if len(specs) > MAX_SEGMENTS:
        raise SchemaError(file, "", "segment", f"{len(specs)} segments, more than {MAX_SEGMENTS}: the guidance "
                          "compiles one branch per segment into the closed loop, whose compile time grows with "
                          "their number")
    p = PlanarPath.from_spec(top["start"], math.radians(top["heading_deg"]), specs, name=path.stem, file=file)
    if not p.length <= MAX_LENGTH_M:
        raise SchemaError(file, "", "segment", f"the path is {p.length:g} m long, more than {MAX_LENGTH_M:g} m "
                          "(it is sampled every metre)")
    return p


def distance_to_polyline(X, Z, path_xz, chunk: int = 512) -> np.ndarray:
    """Unsigned distance of points (X, Z) to a polyline (exact for the polyline).

    Parameters
    ----------
    X, Z : array_like (N,)
        Points [m].
    path_xz : array_like (M, 2)
        Polyline vertices (X, Z) [m], e.g. ``SimResult.path_xz`` (1 m apart).
    chunk : int
        Points per vectorised block (memory ~ chunk * M).

    Returns
    -------
    ndarray (N,)
        Distances [m]; NaN for non-finite points.
    """
    X = np.ravel(np.asarray(X, float))
    Z = np.ravel(np.asarray(Z, float))
    P = np.asarray(path_xz, float)
    if P.ndim != 2 or P.shape[1] != 2 or len(P) == 0:
        raise ValueError("path_xz must be an (M, 2) array with M >= 1")
    out = np.full(X.shape, np.nan)
    if len(P) == 1:
        return np.hypot(X - P[0, 0], Z - P[0, 1])
    A, B = P[:-1], P[1:]
    D = B - A
    L2 = np.maximum(np.sum(D * D, axis=1), 1e-300)
    ok = np.isfinite(X) & np.isfinite(Z)
    idx = np.nonzero(ok)[0]
    for k0 in range(0, len(idx), chunk):
        ii = idx[k0:k0 + chunk]
        px = X[ii, None] - A[None, :, 0]
        pz = Z[ii, None] - A[None, :, 1]
        s = np.clip((px * D[None, :, 0] + pz * D[None, :, 1]) / L2[None, :], 0.0, 1.0)
        dx = px - s * D[None, :, 0]
        dz = pz - s * D[None, :, 1]
        out[ii] = np.sqrt(np.min(dx * dx + dz * dz, axis=1))
    return out


def first_loop(P: np.ndarray) -> np.ndarray:
    """A sampled path (M, 2) up to its first return to the start, closed exactly.

    A circle of several turns gives one turn (drawn and measured once); any
    other path is returned as it is.
    """
    P = np.asarray(P, float)
    if len(P) < 3:
        return P
    step = np.hypot(*np.diff(P, axis=0).T)
    s = np.r_[0.0, np.cumsum(step)]
    d0 = np.hypot(P[:, 0] - P[0, 0], P[:, 1] - P[0, 1])
    tol = 1.5 * max(float(np.median(step)), 1e-9)
    back = np.nonzero((s > 4 * tol) & (s > 2.0 * d0 + 4 * tol) & (d0 < tol))[0]
    if not len(back):
        return P
    k = int(back[0])
    while k + 1 < len(P) and d0[k + 1] < d0[k]:  # the sample nearest the start
        k += 1
    return np.vstack([P[: k + 1], P[:1]])  # closed exactly: no gap at the start
