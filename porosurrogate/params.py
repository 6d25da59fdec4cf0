"""Material, contact and geometry parameters, presets and validation (SI units).

Every dataclass validates itself on construction; a bad value raises
:class:`ParameterError` whose one-line message names the field, the value and
the allowed range.  ``replace`` gives a validated copy with overrides.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


class ParameterError(ValueError):
    """A user-supplied value is outside its allowed range."""


def _check(name: str, value, low=None, high=None, low_open=True, high_open=False, unit=""):
    """Raise ParameterError unless ``low < value <= high`` (openness configurable)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {value!r} is not a number") from None
    if math.isnan(v) or math.isinf(v):
        raise ParameterError(f"{name} = {value} is not a finite number")
    lo_ok = low is None or (v > low if low_open else v >= low)
    hi_ok = high is None or (v < high if high_open else v <= high)
    if not (lo_ok and hi_ok):
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        rng = f"{'(' if low_open else '['}{lo}, {hi}{')' if high_open or high is None else ']'}"
        raise ParameterError(f"{name} = {v:g} is out of range: allowed {rng}{' ' + unit if unit else ''}")
    return v


class _Validated:
    """Mixin: validate on construction, ``replace`` with overrides by field name."""

    _limits: dict = {}

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name in self._limits:
                lo, hi, lo_open, hi_open, unit = self._limits[f.name]
                object.__setattr__(
                    self, f.name, _check(f.name, getattr(self, f.name), lo, hi, lo_open, hi_open, unit)
                )

    def replace(self, **overrides):
        names = {f.name for f in dataclasses.fields(self)}
        for key in overrides:
            if key not in names:
                raise ParameterError(
                    f"unknown parameter {key!r}: allowed {', '.join(sorted(names))}"
                )
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Material(_Validated):
    """Biphasic material (paper Eq. 3-6, DESIGN.md section 2).

    shear_modulus G [Pa], bulk_modulus K [Pa], alpha (Biot-Willis, (0, 1]),
    chi fluid compressibility [1/Pa], porosity eps0 [-], viscosity eta [Pa s],
    kappa intrinsic permeability [m^2].
    """

    shear_modulus: float
    bulk_modulus: float
    alpha: float
    chi: float
    porosity: float
    viscosity: float
    kappa: float

    _limits = {
        "shear_modulus": (0.0, None, True, False, "Pa"),
        "bulk_modulus": (0.0, None, True, False, "Pa"),
        "alpha": (0.0, 1.0, True, False, ""),
        "chi": (0.0, None, False, False, "1/Pa"),
        "porosity": (0.0, 1.0, False, True, ""),
        "viscosity": (0.0, None, True, False, "Pa s"),
        "kappa": (0.0, None, True, False, "m^2"),
    }

    @property
    def mobility(self) -> float:
        """Darcy mobility k = kappa / eta [m^4/(N s)]."""
        return self.kappa / self.viscosity

    @property
    def storage(self) -> float:
        """Biot storage S = eps0 chi + (1 - alpha)(alpha - eps0)/K [1/Pa].

        Raises ParameterError if the combination gives S < 0 (possible when
        porosity > alpha with small chi)."""
        s = self.porosity * self.chi + (1.0 - self.alpha) * (self.alpha - self.porosity) / self.bulk_modulus
        if s < 0:
            raise ParameterError(
                f"storage S = {s:g} 1/Pa is negative for alpha = {self.alpha:g}, porosity = "
                f"{self.porosity:g}, chi = {self.chi:g}: allowed S >= 0 (raise chi or alpha)"
            )
        return s

    @property
    def lame_mu(self) -> float:
        """Small-strain shear modulus of the energy, mu = alpha G [Pa]."""
        return self.alpha * self.shear_modulus

    @property
    def lame_lambda(self) -> float:
        """Small-strain Lame lambda of the energy, (1 - alpha) K [Pa]."""
        return (1.0 - self.alpha) * self.bulk_modulus

    @property
    def aggregate_modulus(self) -> float:
        """Confined (P-wave) modulus M = lambda + 2 mu [Pa]."""
        return self.lame_lambda + 2.0 * self.lame_mu

    def uniaxial_stress(self, stretch: float) -> float:
        """Exact drained first Piola stress -P_zz [Pa] (compression positive) for F = diag(1, 1, stretch)."""
        lam = stretch
        return self.lame_mu * (1.0 / lam - lam) + self.lame_lambda * (1.0 - lam)


PRESETS = {
    # M = 0.6 MPa with nu = 0: G = M/2, K = M/3 (DESIGN.md section 2)
    "cartilage": Material(
        shear_modulus=0.3e6, bulk_modulus=0.2e6, alpha=0.9, chi=0.1e-9, porosity=0.8,
        viscosity=1e-3, kappa=5e-19,
    ),
    # paper Table 1; kappa is the campaign's variable, 1e-15 the paper's mid point
    "bearing": Material(
        shear_modulus=30e3, bulk_modulus=20e3, alpha=0.9, chi=0.1e-9, porosity=0.8,
        viscosity=1e-3, kappa=1e-15,
    ),
}


def preset(name: str, **overrides) -> Material:
    """Material preset by name with optional overrides by field name."""
    if name not in PRESETS:
        raise ParameterError(f"unknown preset {name!r}: allowed {', '.join(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]


@dataclass(frozen=True)
class Contact(_Validated):
    """Exponential penalty contact p_c(h) = p0 10^(beta2 (h_min - h)) [Pa], capped at ``cap``
    and continued linearly above it (DESIGN.md sections 2 and 7)."""

    p0: float = 1.0
    beta2: float = 3e7
    h_min: float = 1e-6
    cap: float = 1e5

    _limits = {
        "p0": (0.0, None, True, False, "Pa"),
        "beta2": (0.0, None, True, False, "1/m"),
        "h_min": (0.0, None, False, False, "m"),
        "cap": (0.0, None, True, False, "Pa"),
    }


WIDTH_RANGE = (1.0e-3, 10.0e-3)  # widths the reference-mesh map supports [m]


@dataclass(frozen=True)
class BearingGeometry(_Validated):
    """Ring sector (paper Table 1): radii [m], sector angle [deg], full width [m],
    interference delta [m], rotation speed Omega [rad/s]."""

    width: float = 3.5e-3
    speed: float = 1.0
    interference: float = 0.1e-3
    inner_radius: float = 98e-3
    outer_radius: float = 100e-3
    sector_deg: float = 80.0

    _limits = {
        "width": (WIDTH_RANGE[0], WIDTH_RANGE[1], False, False, "m"),
        "speed": (0.0, None, True, False, "rad/s"),
        "interference": (0.0, None, True, False, "m"),
        "inner_radius": (0.0, None, True, False, "m"),
        "outer_radius": (0.0, None, True, False, "m"),
        "sector_deg": (0.0, 180.0, True, False, "deg"),
    }

    def __post_init__(self):
        super().__post_init__()
        if self.outer_radius <= self.inner_radius:
            raise ParameterError(
                f"outer_radius = {self.outer_radius:g} must exceed inner_radius = {self.inner_radius:g} m"
            )

    @property
    def thickness(self) -> float:
        return self.outer_radius - self.inner_radius


MESH_LEVELS = ("coarse", "default", "fine")


def check_mesh_level(level: str) -> str:
    if level not in MESH_LEVELS:
        raise ParameterError(f"mesh = {level!r} is unknown: allowed {', '.join(MESH_LEVELS)}")
    return level


def parse_overrides(items) -> dict:
    """Parse ``NAME=VALUE`` strings into a dict of floats (the CLI's ``--param``)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ParameterError(f"--param {item!r} must be NAME=VALUE")
        name, value = item.split("=", 1)
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ParameterError(f"--param {name.strip()} = {value!r} is not a number") from None
    return out
