"""Model callables for snapshot campaigns (the interface the runner talks to).

A *model* is a small picklable object (it travels to pool and dask workers;
nothing is ever pickled to disk) with

``name``                    identifier stored in the dataset (``model`` attribute)
``mesh``                    mesh level ("coarse", "default", "fine")
``solve(point, initial)``   one full-order solve at ``point`` = {kappa [m^2], width [m],
                            speed [rad/s], interference [m]}, started from ``initial``
                            (the ``.x`` of a converged neighbour, or None).  Returns an
                            object with ``.qoi`` (dict of floats, SI), ``.x`` (state
                            vector), ``.fields()`` ({"u": (N2, 3) m, "p": (N1,) Pa}) and
                            ``.stats`` (``newton_iterations`` at least).  Raises on
                            failure (``ConvergenceError``, ``ParameterError``, ...).
``qoi_metadata()``          {qoi name: (units, long_name)} for every QoI it returns
``reference_mesh()``        {"nodes": (N2, 3) reference coordinates, "cells": (E, 10) P2
                            tetrahedra (scikit-fem node order: 4 vertices then 6 edges),
                            "n_vertices": N1, "coordinate_map": text}
``physical_nodes(nodes, width)``  reference -> physical coordinates [m]
``attrs()``                 material and model settings for the dataset's global attributes

:class:`BearingModel` is the production model (the steady rotating bearing of
``porosurrogate.fom.bearing``).  :class:`ConfinedCompressionModel` is a cheap
real full-order model with the same interface, a load-relaxation test of the
bearing material; it exists so that the runner can be exercised quickly and
is *not* the bearing (see its docstring for how the three design parameters
enter it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..params import ParameterError, _check, check_mesh_level, preset

# Units and long names of the bearing QoIs (DESIGN.md section 2: forces along the wall
# normal e_y for the full width).
BEARING_QOIS = {
    "fluid_load_bs": ("N", "fluid load on the backing surface"),
    "solid_load_bs": ("N", "solid load on the backing surface"),
    "fluid_load_ls": ("N", "fluid (film) load on the lubricating surface"),
    "solid_load_ls": ("N", "solid (contact penalty) load on the lubricating surface"),
    "fluid_load_fraction_bs": ("1", "fluid load fraction F_f/(F_f + F_s) on the backing surface"),
    "fluid_load_fraction_ls": ("1", "fluid load fraction F_f/(F_f + F_s) on the lubricating surface"),
    "fluid_solid_ratio_bs": ("1", "fluid/solid load ratio on the backing surface"),
    "fluid_solid_ratio_ls": ("1", "fluid/solid load ratio on the lubricating surface"),
    "peak_pressure": ("Pa", "peak pore pressure"),
    "min_pressure": ("Pa", "minimum pore pressure"),
    "peak_von_mises": ("Pa", "peak von Mises stress of the solid (Cauchy, effective)"),
    "min_gap": ("m", "minimum film gap"),
    "force_balance_residual": ("1", "relative global force balance residual (a check)"),
    "total_load": ("N", "total wall load (film + contact) along e_y"),
    "backing_reaction": ("N", "reaction of the backing surface and sector cuts along e_y"),
}
# location QoIs: <quantity>_<coordinate>
_LOCATION_UNITS = {"theta": ("rad", "angular position"), "r": ("m", "radial position"),
                   "z": ("m", "axial position"), "x": ("m", "x position"), "y": ("m", "y position")}


def metadata_for(name: str, table: dict) -> tuple[str, str]:
    """(units, long_name) of a QoI from ``table`` or the location rule ``<qoi>_<coordinate>``."""
    if name in table:
        return table[name]
    base, _, coord = name.rpartition("_")
    if coord in _LOCATION_UNITS and base in table:
        units, what = _LOCATION_UNITS[coord]
        return units, f"{what} of the {table[base][1]}"
    if coord in _LOCATION_UNITS and base.endswith("_at") and base[:-3] in table:
        units, what = _LOCATION_UNITS[coord]
        return units, f"{what} of the {table[base[:-3]][1]}"
    raise KeyError(name)


def _mesh_dict(space, coordinate_map: str, units: str) -> dict:
    return {"nodes": np.asarray(space.nodes2_coordinates(), float),
            "cells": np.asarray(space.basis_u.element_dofs.T, np.int64),
            "n_vertices": int(space.n_p), "coordinate_map": coordinate_map, "units": units}


# --------------------------------------------------------------------------- bearing
@dataclass
class BearingModel:
    """The steady rotating bearing (``porosurrogate.fom.bearing.solve_bearing``), material
    preset "bearing" with kappa from the design point and any ``material`` overrides."""

    mesh: str = "coarse"
    solver: str = "auto"
    material: dict = field(default_factory=dict)
    name: str = "bearing"

    def __post_init__(self):
        check_mesh_level(self.mesh)
        preset("bearing", **self.material)  # validate overrides now, in the client

    def solve(self, point: dict, initial=None):
        from ..fom import bearing
        from ..params import BearingGeometry

        mat = preset("bearing", **{**self.material, "kappa": point["kappa"]})
        geo = BearingGeometry(width=point["width"], speed=point["speed"], interference=point["interference"])
        return bearing.solve_bearing(mat, geo, mesh=self.mesh, initial=initial, solver=self.solver, progress=False)

    def path_step(self, point: dict, initial):
        """One Newton solve at ``point`` from ``initial.x`` (a converged state nearby), to the
        solve's final tolerance, without ``solve_bearing``'s fallbacks (log kappa continuation,
        start-up): a step of a homotopy path (``paths.homotopy``), where a failure is answered by
        a shorter step.  Returns an object with ``.x`` (the state) and ``.stats``
        (``newton_iterations``); raises ``ConvergenceError``."""
        from types import SimpleNamespace

        from ..fom import bearing
        from ..fom.newton import NewtonStats
        from ..params import BearingGeometry

        mat = preset("bearing", **{**self.material, "kappa": point["kappa"]})
        geo = BearingGeometry(width=point["width"], speed=point["speed"], interference=point["interference"])
        fom = bearing.BearingModel(mat, geo, self.mesh)
        x = np.array(getattr(initial, "x", initial), float)
        if x.shape != (fom.n_dofs,):
            raise ParameterError(f"initial state has {x.size} values: allowed {fom.n_dofs} (mesh level {self.mesh!r})")
        x[fom.fixed] = 0.0  # every Dirichlet value of the bearing is zero
        stats = NewtonStats()
        label = (f"path step (kappa={point['kappa']:.3e}, width={point['width'] * 1e3:.3f} mm, "
                 f"speed={point['speed']:.3f} rad/s)")
        x = fom.newton(x, fom.linear_solver(self.solver), label, stats, final=True)
        return SimpleNamespace(x=x, stats={"newton_iterations": stats.iterations,
                                           "factorizations": stats.factorizations})

    def qoi_metadata(self) -> dict:
        return dict(BEARING_QOIS)

    def state(self, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The full model's state vector of stored fields (the inverse of the solution's
        ``fields()``): [u / L raveled, p / G], L = 1 mm, G the solid's shear modulus."""
        from ..fom.bearing import LENGTH

        G = preset("bearing", **self.material).shear_modulus
        return np.concatenate([np.asarray(u, float).ravel() / LENGTH, np.asarray(p, float) / G])

    def reference_mesh(self) -> dict:
        from ..fom import bearing

        ref = bearing.reference_mesh(self.mesh)
        return normalise_mesh(ref, "X, Y [m] as stored; Z = (width / 2) * zeta, zeta in [0, 1] "
                                   "(half width, symmetry plane Z = 0, side wall zeta = 1)", "m m 1 (X, Y, zeta)")

    def physical_nodes(self, nodes: np.ndarray, width: float) -> np.ndarray:
        from ..fom import bearing

        if hasattr(bearing, "physical_coordinates"):
            return np.asarray(bearing.physical_coordinates(nodes, width))
        out = np.array(nodes, float)
        out[:, 2] *= width / 2.0
        return out

    def attrs(self) -> dict:
        mat = preset("bearing", **self.material)
        out = {f"material_{k}": float(v) for k, v in mat.to_dict().items() if k != "kappa"}
        out.update(model=self.name, mesh_level=self.mesh, material_preset="bearing")
        return out


def normalise_mesh(ref, coordinate_map: str, units: str) -> dict:
    """Reference mesh as the dict above, from a MixedSpace-like object, a scikit-fem mesh or a dict."""
    if isinstance(ref, dict):
        out = dict(ref)
        out.setdefault("coordinate_map", coordinate_map)
        out.setdefault("units", units)
        return out
    if hasattr(ref, "nodes2_coordinates"):
        return _mesh_dict(ref, coordinate_map, units)
    if isinstance(ref, tuple) and len(ref) == 2:  # (points (N, 3), tets (E, 4)) of the vertices
        from skfem import MeshTet

        # contiguous (3, N) and (4, E) arrays: scikit-fem copies any other layout and warns about it on
        # stderr, once per chain of a campaign
        ref = MeshTet(np.ascontiguousarray(np.transpose(ref[0]), dtype=float),
                      np.ascontiguousarray(np.transpose(ref[1]), dtype=np.int64))
    if hasattr(ref, "p") and hasattr(ref, "t"):  # scikit-fem MeshTet: build the P2 numbering
        from skfem import CellBasis, ElementTetP2

        b = CellBasis(ref, ElementTetP2(), intorder=2)
        return {"nodes": np.asarray(b.doflocs.T, float), "cells": np.asarray(b.element_dofs.T, np.int64),
                "n_vertices": int(ref.p.shape[1]), "coordinate_map": coordinate_map, "units": units}
    raise TypeError(f"cannot read a reference mesh from {type(ref).__name__}")


# --------------------------------------------------------------------------- relaxation
@dataclass
class _RelaxResult:
    qoi: dict
    x: np.ndarray
    stats: dict
    _fields: dict

    def fields(self) -> dict:
        return self._fields


@dataclass
class ConfinedCompressionModel:
    """Load-relaxation of a confined cube of the bearing material (a cheap full-order model).

    Not the bearing: it reuses the relaxation FOM (``fom.relaxation.ConfinedCompression``,
    backward Euler) so that campaigns can be run and tested in seconds.  The design
    parameters enter as follows:

    - kappa [m^2]: the material's permeability (bearing preset otherwise);
    - width [m]: the specimen height H (the cube side), so the consolidation time
      scales with width^2 as the bearing's side drainage does;
    - speed [rad/s]: the observation time t_end = ``time_per_radian`` / speed [s], the
      analogue of how long a material point of the rotating bearing stays under load.

    A step traction ``load`` [Pa] acts on the drained top at t = 0; the test starts from
    the undrained state at t = 0+ and takes ``steps`` backward Euler steps, geometrically
    graded, to t_end.  ``initial`` seeds Newton's iteration for the undrained state (it
    does not change the problem), and ``.x`` is that undrained state.  QoIs (SI) at t_end:
    settlement, bottom pore pressure, top and bottom solid stress, fluid load fraction on
    the bottom, and the undrained bottom pressure at t = 0+.
    """

    mesh: str = "coarse"
    steps: int = 6
    load: float = 10e3
    time_per_radian: float = 100.0
    solver: str = "superlu"
    material: dict = field(default_factory=dict)
    name: str = "confined-compression"

    QOIS = {
        "settlement": ("m", "settlement of the loaded top at t_end"),
        "bottom_pressure": ("Pa", "mean pore pressure on the sealed bottom at t_end"),
        "top_solid_stress": ("Pa", "mean solid (effective) stress -P_s,zz on the top at t_end"),
        "bottom_solid_stress": ("Pa", "mean solid (effective) stress -P_s,zz on the bottom at t_end"),
        "fluid_load_fraction_bottom": ("1", "fluid load fraction alpha p/(alpha p + solid stress) on the bottom at t_end"),
        "undrained_pressure": ("Pa", "mean pore pressure on the bottom at t = 0+ (undrained)"),
    }

    def __post_init__(self):
        check_mesh_level(self.mesh)
        if int(self.steps) != self.steps or self.steps < 1:
            raise ParameterError(f"steps = {self.steps} is out of range: allowed integers >= 1")
        _check("load", self.load, 0.0, None, unit="Pa")
        _check("time_per_radian", self.time_per_radian, 0.0, None, unit="s")
        preset("bearing", **self.material)

    def solve(self, point: dict, initial=None):
        from ..fom.linsolve import make_solver
        from ..fom.newton import NewtonStats, newton
        from ..fom.relaxation import ConfinedCompression, geometric_steps

        t0 = time.perf_counter()
        mat = preset("bearing", **{**self.material, "kappa": point["kappa"]})
        height = _check("width", point["width"], 0.0, None, unit="m")
        t_end = self.time_per_radian / _check("speed", point["speed"], 0.0, None, unit="rad/s")
        cc = ConfinedCompression(mat, self.mesh, height)
        sc = cc.scales
        prob = cc.problem(displacement_controlled=False)
        prob.external = cc.traction_vector(self.load)
        solver = make_solver(self.solver)
        storage = sc.storage(mat)
        times = np.concatenate([[0.0], np.cumsum(geometric_steps(t_end, int(self.steps), 200.0))])
        atol = 1e-9 * self.load / sc.stress
        stats = NewtonStats()
        zero = np.zeros(prob.n)
        guess = zero if initial is None else np.asarray(getattr(initial, "x", initial), float)
        if guess.shape != zero.shape:
            raise ParameterError(f"initial state has {guess.size} entries: allowed {zero.size} (same mesh level)")
        cc.cells.set_time_step(storage, 1e-12 * times[1] / sc.time, zero)
        x, st = newton(prob, guess, solver, rtol=1e-10, atol=atol, label="undrained state at t = 0+")
        stats.add(st)
        x_undrained = x.copy()
        undrained = cc.measure(x, prob.residual(x), prob.external)
        for n in range(1, len(times)):
            cc.cells.set_time_step(storage, (times[n] - times[n - 1]) / sc.time, x)
            x, st = newton(prob, x, solver, rtol=1e-10, atol=atol, label=f"time step {n} (t = {times[n]:.4g} s)")
            stats.add(st)
        m = cc.measure(x, prob.residual(x), prob.external)
        alpha_p = mat.alpha * m["bottom_pressure"]
        qoi = {
            "settlement": m["top_displacement"],
            "bottom_pressure": m["bottom_pressure"],
            "top_solid_stress": m["top_solid_stress"],
            "bottom_solid_stress": m["bottom_solid_stress"],
            "fluid_load_fraction_bottom": alpha_p / (alpha_p + m["bottom_solid_stress"]),
            "undrained_pressure": undrained["bottom_pressure"],
        }
        u, p = cc.space.split(x)
        fields = {"u": u * sc.length, "p": p * sc.stress}
        return _RelaxResult({k: float(v) for k, v in qoi.items()}, x_undrained,
                            {"newton_iterations": stats.iterations, "wall_time": time.perf_counter() - t0}, fields)

    def qoi_metadata(self) -> dict:
        return dict(self.QOIS)

    def reference_mesh(self) -> dict:
        from ..fom.mesh import cube_mesh
        from ..fom.space import MixedSpace

        return _mesh_dict(MixedSpace(cube_mesh(self.mesh), intorder=2), "x = width * X (unit cube, side = width)", "1")

    def physical_nodes(self, nodes: np.ndarray, width: float) -> np.ndarray:
        return np.asarray(nodes, float) * width

    def attrs(self) -> dict:
        mat = preset("bearing", **self.material)
        out = {f"material_{k}": float(v) for k, v in mat.to_dict().items() if k != "kappa"}
        out.update(model=self.name, mesh_level=self.mesh, material_preset="bearing", load=float(self.load),
                   time_per_radian=float(self.time_per_radian), time_steps=int(self.steps))
        return out


MODELS = {"bearing": BearingModel, "confined-compression": ConfinedCompressionModel}


def make_model(name: str, **options):
    """Model by name (see MODELS) with keyword options (e.g. ``mesh="coarse"``)."""
    if name not in MODELS:
        raise ParameterError(f"model = {name!r} is unknown: allowed {', '.join(MODELS)}")
    return MODELS[name](**options)
