"""Designs of experiments over (permeability kappa, width w, speed Omega) and their
ordering into continuation chains.

All values are SI: kappa [m^2], width [m] (full bearing width), speed [rad/s].
Sampling happens in the unit cube over the *design coordinates*
(log10 kappa, w, log10 Omega) and is mapped to the bounds (DESIGN.md section 3):

=========  ====================  =========
parameter  default bounds (SI)   scale
=========  ====================  =========
kappa      1e-17 .. 1e-12 m^2    log10
width      1.5e-3 .. 8e-3 m      linear
speed      0.1 .. 10 rad/s       log10
=========  ====================  =========

Kinds: ``sobol`` and ``lhs`` (scipy.stats.qmc, scrambled, seedable), ``grid``
(full tensor grid, end points included) and ``file`` (CSV with a header row
naming the columns ``kappa,width,speed`` in any order, SI units).

``chains`` groups the samples for continuation: samples are clustered by width
and log speed, and within a cluster sorted by decreasing kappa, so each solve
starts from a converged neighbour at a larger permeability (the bearing's
start-up procedure also goes from large to small kappa).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..params import WIDTH_RANGE, ParameterError

PARAMETERS = ("kappa", "width", "speed")
UNITS = {"kappa": "m2", "width": "m", "speed": "rad/s", "interference": "m"}
LOG_SCALE = {"kappa": True, "width": False, "speed": True}
DEFAULT_BOUNDS = {"kappa": (1e-17, 1e-12), "width": (1.5e-3, 8e-3), "speed": (0.1, 10.0)}
KINDS = ("sobol", "lhs", "grid", "file")


def _finite_positive(name: str, value: float, where: str = "") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {value!r}{where} is not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise ParameterError(f"{name} = {value}{where} is out of range: allowed (0, inf) {UNITS[name]}")
    return v


def check_value(name: str, value, where: str = "") -> float:
    """One design value as a float: finite and positive, a width also inside the reference-mesh
    map's range; the one-line error names the value, ``where`` it came from and the range."""
    v = _finite_positive(name, value, where)
    if name == "width" and not WIDTH_RANGE[0] <= v <= WIDTH_RANGE[1]:
        raise ParameterError(f"width = {v:g} m{where} is out of range: allowed "
                             f"[{WIDTH_RANGE[0]:g}, {WIDTH_RANGE[1]:g}] m (the reference mesh map)")
    return v


def check_bounds(bounds: dict | None) -> dict:
    """Complete ``bounds`` {name: (lo, hi)} [SI] with the defaults and validate them."""
    out = dict(DEFAULT_BOUNDS)
    for name, pair in (bounds or {}).items():
        if name not in PARAMETERS:
            raise ParameterError(f"unknown design parameter {name!r}: allowed {', '.join(PARAMETERS)}")
        lo, hi = (_finite_positive(name, v) for v in pair)
        if not lo < hi:
            raise ParameterError(f"bounds of {name}: low {lo:g} must be below high {hi:g} {UNITS[name]}")
        if name == "width" and (lo < WIDTH_RANGE[0] or hi > WIDTH_RANGE[1]):
            raise ParameterError(
                f"width bounds {lo:g}:{hi:g} m are out of range: allowed "
                f"[{WIDTH_RANGE[0]:g}, {WIDTH_RANGE[1]:g}] m (the reference mesh map)")
        out[name] = (lo, hi)
    return out


def parse_bounds(items) -> dict:
    """Parse ``NAME=LO:HI`` strings (SI values, e.g. ``kappa=1e-16:1e-13``) into bounds."""
    out = {}
    for item in items or []:
        if "=" not in item or ":" not in item.split("=", 1)[1]:
            raise ParameterError(f"--bounds {item!r} must be NAME=LO:HI (SI units)")
        name, rng = item.split("=", 1)
        lo, hi = rng.split(":", 1)
        name = name.strip()
        if name not in PARAMETERS:
            raise ParameterError(f"unknown design parameter {name!r}: allowed {', '.join(PARAMETERS)}")
        out[name] = (_finite_positive(name, lo), _finite_positive(name, hi))
    return check_bounds(out)


@dataclass
class Design:
    """A list of parameter points (SI).  ``kappa``, ``width``, ``speed`` are (n,) arrays;
    ``interference`` [m] is the same for every sample (the bearing default 0.1 mm); ``skip`` is
    the number of leading points of the ``sobol`` sequence left out (0 otherwise)."""

    kappa: np.ndarray
    width: np.ndarray
    speed: np.ndarray
    kind: str = "file"
    seed: int | None = None
    bounds: dict = field(default_factory=lambda: dict(DEFAULT_BOUNDS))
    interference: float = 0.1e-3
    skip: int = 0

    def __post_init__(self):
        self.kappa, self.width, self.speed = (np.asarray(a, float).ravel() for a in (self.kappa, self.width, self.speed))
        if not (self.kappa.size == self.width.size == self.speed.size):
            raise ParameterError("design arrays kappa, width, speed must have the same length")

    def __len__(self) -> int:
        return self.kappa.size

    def point(self, i: int) -> dict:
        """Parameters of sample ``i`` as a dict of floats (SI)."""
        return {"kappa": float(self.kappa[i]), "width": float(self.width[i]), "speed": float(self.speed[i]),
                "interference": float(self.interference)}

    def to_dict(self) -> dict:
        return {"kind": self.kind, "seed": self.seed, "skip": self.skip, "interference": self.interference,
                "bounds": {k: list(v) for k, v in self.bounds.items()},
                "kappa": self.kappa.tolist(), "width": self.width.tolist(), "speed": self.speed.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Design":
        return cls(np.array(d["kappa"]), np.array(d["width"]), np.array(d["speed"]), kind=d["kind"],
                   seed=d["seed"], bounds={k: tuple(v) for k, v in d["bounds"].items()},
                   interference=d["interference"], skip=d.get("skip", 0))

    def fingerprint(self) -> str:
        """SHA-256 of the points (exact float repr), to recognise the same design on resume."""
        text = json.dumps([self.kappa.tolist(), self.width.tolist(), self.speed.tolist(), self.interference])
        return hashlib.sha256(text.encode()).hexdigest()


def from_unit(u: np.ndarray, bounds: dict) -> dict:
    """Map points of the unit cube (n, 3), columns in PARAMETERS order, to SI values."""
    out = {}
    for j, name in enumerate(PARAMETERS):
        lo, hi = bounds[name]
        if LOG_SCALE[name]:
            out[name] = 10.0 ** (math.log10(lo) + u[:, j] * (math.log10(hi) - math.log10(lo)))
        else:
            out[name] = lo + u[:, j] * (hi - lo)
    return out


def to_unit(kappa, width, speed, bounds: dict) -> np.ndarray:
    """Inverse of :func:`from_unit`: (n, 3) design coordinates scaled to [0, 1]."""
    cols = []
    for name, v in zip(PARAMETERS, (kappa, width, speed), strict=True):
        lo, hi = bounds[name]
        v = np.asarray(v, float)
        if LOG_SCALE[name]:
            cols.append((np.log10(v) - math.log10(lo)) / (math.log10(hi) - math.log10(lo)))
        else:
            cols.append((v - lo) / (hi - lo))
    return np.column_stack(cols)


def _check_n(n) -> int:
    if int(n) != n or n < 1:
        raise ParameterError(f"n = {n} is out of range: allowed integers >= 1")
    return int(n)


def sobol(n: int, bounds: dict | None = None, seed: int | None = 0, skip: int = 0) -> Design:
    """Scrambled Sobol' points (scipy.stats.qmc.Sobol), points ``skip`` … ``skip + n − 1`` of the
    sequence of ``seed``: ``sobol(n, b, s, skip=k)`` continues ``sobol(k, b, s)`` (the engine is
    fast-forwarded), so a campaign can extend a Sobol' training set with the next points.  Neither
    n nor skip need be a power of two."""
    from scipy.stats import qmc

    b = check_bounds(bounds)
    n = _check_n(n)
    if int(skip) != skip or skip < 0:
        raise ParameterError(f"skip = {skip} is out of range: allowed integers >= 0")
    eng = qmc.Sobol(d=3, scramble=True, seed=seed)
    with warnings.catch_warnings():  # balance properties need 2^m points; any n is still a valid design
        warnings.simplefilter("ignore", UserWarning)
        if skip:  # fast_forward(0) overflows in scipy
            eng.fast_forward(int(skip))
        u = eng.random(n)
    return Design(**from_unit(u, b), kind="sobol", seed=seed, bounds=b, skip=int(skip))


def lhs(n: int, bounds: dict | None = None, seed: int | None = 0) -> Design:
    """Latin hypercube (scipy.stats.qmc.LatinHypercube), one point per stratum of each axis."""
    from scipy.stats import qmc

    b = check_bounds(bounds)
    u = qmc.LatinHypercube(d=3, seed=seed).random(_check_n(n))
    return Design(**from_unit(u, b), kind="lhs", seed=seed, bounds=b)


def grid(n, bounds: dict | None = None) -> Design:
    """Full tensor grid with end points; ``n`` is points per axis (int) or a triple
    (n_kappa, n_width, n_speed).  An axis with one point sits at the middle of its range
    (geometric middle for log axes)."""
    b = check_bounds(bounds)
    counts = (n, n, n) if np.isscalar(n) else tuple(n)
    if len(counts) != 3:
        raise ParameterError(f"grid n = {n!r} must be one integer or three (kappa, width, speed)")
    counts = [_check_n(c) for c in counts]  # every axis, also one asked for with 0 or fewer points
    axes = [np.linspace(0.0, 1.0, c) if c > 1 else np.array([0.5]) for c in counts]
    mesh = np.meshgrid(*axes, indexing="ij")
    u = np.column_stack([m.ravel() for m in mesh])
    return Design(**from_unit(u, b), kind="grid", seed=None, bounds=b)


def parse_grid_n(text: str):
    """``"5"`` -> 5, ``"5x3x2"`` -> (5, 3, 2)."""
    parts = str(text).lower().split("x")
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        raise ParameterError(f"--n {text!r} must be an integer or NKxNWxNS for a grid") from None
    if len(vals) == 1:
        return vals[0]
    if len(vals) != 3:
        raise ParameterError(f"--n {text!r} must be an integer or NKxNWxNS for a grid")
    return tuple(vals)


def from_csv(path: str, bounds: dict | None = None) -> Design:
    """Points from a CSV file with a header row naming ``kappa,width,speed`` (SI, any order).

    Every value must be a finite positive number and every width inside the reference
    mesh map's range; the error names the line, the value and the allowed range."""
    b = check_bounds(bounds)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise ParameterError(f"cannot read points file {path!r}: {exc.strerror}") from None
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows:
        raise ParameterError(f"points file {path!r} is empty: expected a header row kappa,width,speed")
    header = [c.strip() for c in rows[0]]
    if sorted(header) != sorted(PARAMETERS):
        raise ParameterError(
            f"points file {path!r} has columns {','.join(header)}: expected exactly kappa,width,speed (SI)")
    cols = {name: [] for name in PARAMETERS}
    for lineno, row in enumerate(rows[1:], start=2):
        if len(row) != 3:
            raise ParameterError(f"{path}:{lineno}: expected 3 values, found {len(row)}")
        for name, value in zip(header, row, strict=True):
            cols[name].append(check_value(name, value.strip(), f" on line {lineno} of {path}"))
    if not cols["kappa"]:
        raise ParameterError(f"points file {path!r} has a header but no points")
    return Design(**cols, kind="file", seed=None, bounds=b)


def make_design(kind: str, n=None, bounds=None, seed: int | None = 0, points: str | None = None,
                skip: int = 0) -> Design:
    """Dispatch on ``kind`` (one of KINDS); ``skip`` is for ``sobol`` only."""
    if skip and kind != "sobol":
        raise ParameterError(f"skip = {skip} is only allowed with design 'sobol' (got {kind!r})")
    if kind == "sobol":
        return sobol(n, bounds, seed, skip)
    if kind == "lhs":
        return lhs(n, bounds, seed)
    if kind == "grid":
        return grid(n, bounds)
    if kind == "file":
        if not points:
            raise ParameterError("design 'file' needs --points CSV")
        return from_csv(points, bounds)
    raise ParameterError(f"design = {kind!r} is unknown: allowed {', '.join(KINDS)}")


def chains(design: Design, max_length: int = 6) -> list[list[int]]:
    """Order the samples into continuation chains (lists of sample indices).

    k = ceil(n / max_length) chains of near-equal size: the samples are split
    into g = ceil(sqrt(k)) strips of equal count by width, each strip is sorted
    by log speed and cut into equal pieces of at most ``max_length``, and each
    piece is sorted by decreasing kappa (ties: width, speed, index).  Samples
    of a chain are close in width and speed and step down in kappa, so each
    seeds the next, and the number of cold starts is the number of chains.  The
    result depends only on the design, never on the number of workers, so every
    executor computes the same thing.  Chains are returned longest first.
    """
    n = len(design)
    if int(max_length) != max_length or max_length < 1:
        raise ParameterError(f"chain length = {max_length} is out of range: allowed integers >= 1")
    if n == 0:
        return []
    k = math.ceil(n / max_length)
    g = min(k, math.ceil(math.sqrt(k)))
    with np.errstate(invalid="ignore", divide="ignore"):  # an impossible point (kappa <= 0) still gets a chain
        u = np.nan_to_num(to_unit(design.kappa, design.width, design.speed, design.bounds))
    by_width = np.lexsort((np.arange(n), u[:, 2], u[:, 1]))
    out = []
    for strip in np.array_split(by_width, g):
        strip = strip[np.lexsort((strip, u[strip, 1], u[strip, 2]))]
        for piece in np.array_split(strip, math.ceil(strip.size / max_length)):
            order = np.lexsort((piece, design.speed[piece], design.width[piece], -design.kappa[piece]))
            out.append(piece[order].tolist())
    out.sort(key=lambda ch: (-len(ch), ch[0]))
    return out
