"""Offline stage: POD basis, ECSW sample and weights, QoI tensors (docs/rom.md)."""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from ..params import BearingGeometry, Material, ParameterError
from .basis import band_weights, pod, projection_error, states_from_dataset
from .ecsw import NormalEquations, nnls_gram
from .goal import state_output_rows
from .model import (DEFAULT_BAND_WEIGHT, DEFAULT_ECSW_TOL, DEFAULT_EXACT_FILM_CELLS, DEFAULT_OUTPUT_MIDPOINTS,
                    DEFAULT_OUTPUT_WEIGHT, DEFAULT_SIZE, DEFAULT_TOL, ReducedModel, scaled_parameters)
from .qoi import LOADS, surface_tensors
from .reduced import element_contributions
from .sampled import W_REF, SampledBearing, extract


def _material_from_attrs(ds) -> Material:
    names = [f.name for f in dataclasses.fields(Material) if f.name != "kappa"]
    missing = [n for n in names if f"material_{n}" not in ds.attrs]
    if missing:
        raise ParameterError(f"dataset lacks the material attributes {', '.join('material_' + n for n in missing)}")
    return Material(kappa=1e-14, **{n: float(ds.attrs[f"material_{n}"]) for n in names})


def _training_samples(ds, allow_stale: bool):
    from ..snapshots.store import fom_source_fingerprint

    if ds.attrs.get("model") != "bearing":
        raise ParameterError(f"the dataset's model is {ds.attrs.get('model')!r}: a reduced model needs 'bearing'")
    if "u" not in ds.variables or "p" not in ds.variables:
        raise ParameterError("the dataset has no fields (u, p): generate it with --fields")
    rec = str(ds.attrs.get("fom_source_sha256", "unrecorded"))
    cur = fom_source_fingerprint()
    if rec != cur and not allow_stale:
        raise ParameterError(f"the dataset was computed by another FOM version (fom_source_sha256 {rec[:12]}..., "
                             f"this code {cur[:12]}...): regenerate it")
    ok = np.flatnonzero(np.asarray(ds["status"].values) == 0)
    if ok.size < 2:
        raise ParameterError(f"the dataset has {ok.size} converged samples: a reduced model needs at least 2")
    inter = np.unique(np.asarray(ds["interference"].values)[ok])
    if inter.size != 1:
        raise ParameterError(f"the dataset's samples have {inter.size} interferences: a reduced model needs one")
    return ok, float(inter[0]), rec, cur


def _bar(progress, total, desc):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False)


def train_rom(dataset, tol: float | None = DEFAULT_TOL, size=None, hyper: bool = True, progress: bool = True,
              ecsw_tol: float = DEFAULT_ECSW_TOL, allow_stale: bool = False, indicator_vertices: int = 40,
              vm_per_state: int = 4, perturbation: float = 0.25, max_active: int | None = None,
              indices=None, max_rows: int = 9000, ecsw_checkpoints=(), band_weight: float = DEFAULT_BAND_WEIGHT,
              exact_film_cells: bool = DEFAULT_EXACT_FILM_CELLS,
              output_weight: float = DEFAULT_OUTPUT_WEIGHT,
              output_midpoints: bool = DEFAULT_OUTPUT_MIDPOINTS) -> ReducedModel:
    """Train a reduced model on the converged samples of a snapshot dataset (an xarray
    Dataset from ``snapshots.store.open_dataset``, its path, or a list of paths of campaigns
    to concatenate: ``snapshots.store.concat``).

    ``tol`` / ``size``: POD truncation of each block (energy left out / number of modes; a
    pair (r_u, r_p) for sizes per block).  ``hyper``: ECSW of the cells to ``ecsw_tol``
    (False: every cell with weight 1).  ``allow_stale``: accept a dataset computed by
    another FOM revision (development only; the model records both fingerprints).
    ``indices``: train on these dataset positions only (default: every converged sample).
    ECSW training states: every converged snapshot's projection V V^T x_i, and for as many
    samples as ``max_rows`` (rows of the NNLS system, r per state) allows, the state a
    fraction ``perturbation`` of the way to its nearest neighbour's (an off-manifold state
    like a Newton iterate).  ``exact_film_cells``: the cells with a vertex on the film zone
    keep weight 1 and ECSW fits the others (:func:`film_cells`).  ``output_weight``: the weight
    beta of the four loads' rows in the ECSW system (``rom.goal``; 0: residual rows only); the
    residual budget ``ecsw_tol`` times the residual rows' norm is shared by both kinds.
    ``output_midpoints``: the loads' rows also at each sample's midpoint with its nearest
    neighbour (the mean of the two states at the midpoint of their scaled parameters), so the
    fit sees states between the training points as well."""
    from ..fom.bearing import BearingModel
    from ..fom.qoi import cell_fields
    from ..snapshots.store import open_datasets

    t_start = time.perf_counter()
    if isinstance(dataset, (str, list, tuple)):
        src = dataset if isinstance(dataset, str) or len(dataset) > 1 else dataset[0]
        ds = open_datasets(dataset)
    else:
        src, ds = dataset.attrs.get("title", "dataset"), dataset
    ok, interference, rec_fp, cur_fp = _training_samples(ds, allow_stale)
    if indices is not None:
        indices = np.asarray(indices, int)
        bad = np.setdiff1d(indices, ok)
        if bad.size:
            raise ParameterError(f"training indices {bad.tolist()} are not converged samples of the dataset")
        ok = indices
    if size is not None and tol is not None:
        raise ParameterError("give --tol or --size, not both")
    if size is None and tol is None:
        size = tuple(min(n, len(ok)) for n in DEFAULT_SIZE)
    level = str(ds.attrs.get("mesh_level", ""))
    mat = _material_from_attrs(ds)
    L, G = 1e-3, mat.shear_modulus
    X = states_from_dataset(ds, ok, L, G)
    ref = BearingModel(mat, BearingGeometry(width=W_REF, speed=1.0, interference=interference), level)
    n_u = ref.space.n_u
    if X.shape[0] != ref.n_dofs:
        raise ParameterError(f"the dataset's fields have {X.shape[0]} DOFs, the {level} mesh {ref.n_dofs}")
    on_fixed, largest = (float(np.abs(X[ref.fixed]).max()) if ref.fixed.size else 0.0), float(np.abs(X).max())
    if on_fixed > 1e-10 * largest:
        raise ParameterError(f"the dataset's fields do not vanish on the constrained DOFs ({on_fixed:.2e} "
                             f"nondimensional, largest value {largest:.2e})")
    su = sp = size
    if isinstance(size, (tuple, list)):
        su, sp = size
    wu = None
    if band_weight != 1.0:
        # weighted POD inner product: the displacement of the contact band's nodes (the film-zone
        # facets of the lubricating surface) counts band_weight^2 times, so the basis resolves the
        # gap there (DESIGN.md section 8: the penalty turns 10-100 nm of gap error into MPa)
        wu = band_weights(n_u, np.unique(ref.film_surface.nodes2), band_weight)
    Vu, sv_u = pod(X[:n_u] if wu is None else wu[:, None] * X[:n_u], tol, su)
    if wu is not None:
        Vu, _ = np.linalg.qr(Vu / wu[:, None])
    Vp, sv_p = pod(X[n_u:], tol, sp)
    ru, rp = Vu.shape[1], Vp.shape[1]
    V = np.zeros((ref.n_dofs, ru + rp))
    V[:n_u, :ru] = Vu
    V[n_u:, ru:] = Vp
    # the snapshots vanish on the constrained DOFs, so their POD modes do in exact arithmetic; the SVD
    # leaves round-off there that grows in the trailing modes (~eps ||X|| / s_i: 5e-10 at 254 modes
    # of 254 snapshots), and those rows are set to zero; dirichlet_max records the largest before
    dirichlet = float(np.abs(V[ref.fixed]).max()) if ref.fixed.size else 0.0
    V[ref.fixed] = 0.0
    Qt = (V.T @ X).T  # (ns, r)
    # contact band: the lubricating facets of the film zone (the penalty pressure elsewhere is
    # checked negligible on the training states)
    band = np.flatnonzero(np.isin(ref.ls.facets, ref.film_surface.facets))
    off = np.setdiff1d(np.arange(ref.ls.n_facets), band)
    off_load = max(float((ref.law(ref.contact.gap(X[:, j]))[0][off] * ref.ls.dA[off]).sum()) for j in range(X.shape[1]))
    n_cells = ref.space.n_elements
    data_all = extract(ref, np.arange(n_cells), np.arange(ref.film_surface.n_facets), band)
    qoi_tensors = surface_tensors(ref, Vu, Vp)
    goal = hyper and output_weight > 0
    goal_rows, goal_targets, all_bases = [], [], None
    k = np.asarray(ds["kappa"].values, float)
    w = np.asarray(ds["width"].values, float)
    om = np.asarray(ds["speed"].values, float)
    scaled = scaled_parameters(k[ok], w[ok], om[ok], (np.zeros(3), np.ones(3)))
    lo, hi = scaled.min(axis=0), scaled.max(axis=0)
    zs = (scaled - lo) / np.where(hi > lo, hi - lo, 1.0)
    n_pert = int(np.clip(max_rows // max(ru + rp, 1) - len(ok), 0, len(ok))) if perturbation > 0 else 0
    pert = set(np.linspace(0, len(ok) - 1, n_pert).round().astype(int).tolist()) if n_pert else set()
    vm_cells = set()
    score = np.zeros(ref.space.n_p)
    # the ECSW system's normal equations: rows (state, block, reduced row), columns the cells;
    # each block scaled by its exact residual
    system = NormalEquations(n_cells) if hyper else None
    bar = _bar(progress, len(ok), "train-rom: element contributions")
    from ..fom.assembly import assemble_vector

    for j, i in enumerate(ok):
        sb = SampledBearing.at(data_all, mat, interference, ref.options, k[i], w[i], om[i])
        g = sb.space.global_dofs(n_u)
        Vl = V[g]
        d = np.linalg.norm(zs - zs[j], axis=1)
        d[j] = np.inf
        nn = int(np.argmin(d)) if len(ok) > 1 else j
        states = [Qt[j]] + ([Qt[j] + perturbation * (Qt[nn] - Qt[j])] if j in pert else [])
        for n_state, q in enumerate(states if hyper else ()):
            xl = Vl @ q
            Gi = element_contributions(sb, Vl, "cells", xl)  # (E, r)
            for blk in (slice(0, ru), slice(ru, ru + rp)):
                Gb = Gi[:, blk].T
                bb = Gb.sum(axis=1)
                nb = np.linalg.norm(bb)
                scale = 1.0 / nb if nb > 0 else 0.0
                system.add_rows(Gb * scale, bb * scale)
            if goal and n_state == 0:
                # the loads' rows (rom.goal) at the converged state, from its unreduced tangent
                a, t, all_bases = state_output_rows(sb, Vl, ru, qoi_tensors, q, Gi, all_bases)
                system.add_rows(output_weight * a, output_weight * t)
                goal_rows.append(a)
                goal_targets.append(t)
                if output_midpoints and nn != j:
                    a, t, all_bases = _midpoint_rows(data_all, mat, interference, ref.options, Vl, ru, qoi_tensors,
                                                     (k[i], w[i], om[i]), (k[ok[nn]], w[ok[nn]], om[ok[nn]]),
                                                     0.5 * (Qt[j] + Qt[nn]), all_bases)
                    system.add_rows(output_weight * a, output_weight * t)
                    goal_rows.append(a)
                    goal_targets.append(t)
        # von Mises peaks of the true state; residual of the projected state per vertex
        xtrue = X[g, j]
        _, vm = cell_fields(sb, xtrue)
        top = np.argsort(vm.max(axis=1))[-vm_per_state:]
        vm_cells.update(int(c) for c in top)
        xl = Vl @ Qt[j]
        rl = np.zeros(g.size)
        for name, t in sb.terms.items():
            Re, _ = t.local(xl, None, None, False)
            rl += assemble_vector(g.size, sb.local_dofs(name), Re)
        rg = np.zeros(ref.n_dofs)
        rg[g] = rl
        rg[ref.fixed] = 0.0
        ru_v = np.linalg.norm(rg[:n_u].reshape(-1, 3)[: ref.space.n_p], axis=1)
        score = np.maximum(score, ru_v + np.abs(rg[n_u:]))
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    ecsw_info = {"tolerance": None, "residual": 0.0, "states": 0}
    if hyper:
        bar = _bar(progress, None, "train-rom: ECSW (NNLS)")

        def prog(it, nact, rel):
            if bar is not None:
                bar.set_postfix_str(f"{nact} cells, residual {rel:.2e}")
                bar.update()

        t0 = time.perf_counter()
        ckpt = {float(c): None for c in ecsw_checkpoints if c > ecsw_tol}
        exact = film_cells(ref) if exact_film_cells else np.zeros(0, int)
        # the loads' rows share the residual rows' budget: ||G xi - b|| <= ecsw_tol ||b_residual||
        bb_out = output_weight ** 2 * sum(float(t @ t) for t in goal_targets)
        share = np.sqrt((system.bb - bb_out) / system.bb) if system.bb > 0 else 1.0
        xi, rel = nnls_gram(system.gram(), system.c, system.bb, ecsw_tol * share, max_active=max_active,
                            progress=prog, checkpoints=ckpt, fixed=exact)
        if bar is not None:
            bar.close()
        ecsw_info = {"tolerance": ecsw_tol, "residual": rel / share, "states": len(ok) + len(pert),
                     "perturbed_states": len(pert), "exact_film_cells": int(exact.size),
                     "rows": system.rows, "seconds": time.perf_counter() - t0, "output_weight": float(output_weight)}
        if goal:
            err = np.abs(np.stack([a @ xi - t for a, t in zip(goal_rows, goal_targets)]))  # (states, 4)
            ecsw_info["output_rows"] = int(err.size)
            ecsw_info["output_midpoints"] = bool(output_midpoints)
            ecsw_info["output_error"] = {"median": np.median(err, axis=0).tolist(), "max": err.max(axis=0).tolist(),
                                         "loads": list(LOADS)}
        del goal_rows
        del system
    else:
        xi = np.ones(n_cells)
    ind_v = np.argsort(score)[-indicator_vertices:] if indicator_vertices > 0 else np.zeros(0, int)
    pv = ref.space.basis_p.element_dofs  # (4, E)
    patch = np.flatnonzero(np.isin(pv, ind_v).any(axis=0))
    cells = np.union1d(np.union1d(np.flatnonzero(xi > 0), np.array(sorted(vm_cells), int)), patch)
    data = extract(ref, cells, np.arange(ref.film_surface.n_facets), band)
    data["cell_weight"] = xi[cells]
    data["cell_vm"] = np.isin(cells, list(vm_cells)).astype(float)
    data["cell_indicator"] = np.isin(cells, patch).astype(float)
    data["film_weight"] = np.ones(ref.film_surface.n_facets)
    data["contact_weight"] = np.ones(band.size)
    ind_dofs = np.concatenate([(3 * ind_v[:, None] + np.arange(3)).ravel(), n_u + ind_v])
    ind_dofs = np.setdiff1d(ind_dofs, ref.fixed)
    arrays = {f"s_{key}": val for key, val in data.items()}
    arrays.update(qoi_tensors)
    P = ref.mesh.p
    arrays.update({
        "V": V, "sv_u": sv_u, "sv_p": sv_p, "train_q": np.ascontiguousarray(Qt),
        "train_sample": np.asarray(ds["sample"].values)[ok].astype(np.int64),
        "train_kappa": k[ok], "train_width": w[ok], "train_speed": om[ok], "param_lo": lo, "param_hi": hi,
        "indicator_dofs": np.sort(ind_dofs).astype(np.int64),
        "vertex_theta": np.arctan2(P[0], P[1]), "vertex_r": np.hypot(P[0], P[1]) * L,
        "vertex_zeta": P[2] / (W_REF / 2.0 / L),
    })
    opt = dataclasses.asdict(ref.options)
    meta = {
        "material": mat.to_dict(), "interference": interference, "options": opt, "mesh_level": level,
        "fom_source_sha256": cur_fp, "dataset_fom_source_sha256": rec_fp,
        "dataset_mesh_sha256": str(ds.attrs.get("mesh_sha256", "unrecorded")),
        "dataset": str(src) if isinstance(src, str) else [str(p) for p in src],
        "tol": tol, "size": size if not isinstance(size, tuple) else list(size), "hyper": bool(hyper),
        "ecsw": ecsw_info, "r_u": ru, "r_p": rp, "n_u": n_u, "n_dofs": int(ref.n_dofs),
        "n_cells": n_cells, "n_film_facets": int(ref.film_surface.n_facets), "n_ls_facets": int(ref.ls.n_facets),
        "atol": 1e-9, "n_train": int(len(ok)), "contact_load_off_band": off_load,
        "dirichlet_max": dirichlet, "w_ref": W_REF, "band_weight": band_weight,
        "train_projection_error": {"u": float(projection_error(Vu, X[:n_u]).max()),
                                   "p": float(projection_error(Vp, X[n_u:]).max())},
        "offline_seconds": time.perf_counter() - t_start,
    }
    rom = ReducedModel(meta, arrays)
    if hyper:
        rom.ecsw_path_ = {c: v for c, v in ckpt.items() if v is not None}  # looser fits, not saved
    return rom


def _midpoint_rows(data_all, mat, interference, options, V_loc, r_u, tensors, p1, p2, q, bases):
    """``rom.goal.state_output_rows`` at the midpoint of two training samples' parameters p1, p2
    = (kappa, width, speed) in the scaled space (geometric means of kappa and speed, the mean
    width), at the state q (the mean of their states)."""
    sb = SampledBearing.at(data_all, mat, interference, options, np.sqrt(p1[0] * p2[0]), 0.5 * (p1[1] + p2[1]),
                     np.sqrt(p1[2] * p2[2]))
    G = element_contributions(sb, V_loc, "cells", V_loc @ q)
    return state_output_rows(sb, V_loc, r_u, tensors, q, G, bases)


def film_cells(ref) -> np.ndarray:
    """The cells with a vertex on the film zone of the reference bearing (285 of 7440 on
    ``coarse``): the layer under the lubricated band, where the film's flux exchange and the
    penalty contact act (docs/rom.md, section 3)."""
    if ref.film is None:
        return np.zeros(0, int)
    return np.flatnonzero(np.isin(ref.mesh.t, ref.film_vertices).any(axis=0))


def with_cell_weights(rom: ReducedModel, xi: np.ndarray, label: str = "") -> ReducedModel:
    """The model with other ECSW cell weights ``xi`` (over all cells; e.g. a looser fit from
    ``rom.ecsw_path_``), keeping its QoI and indicator cells."""
    from ..fom.bearing import BearingModel

    ref = BearingModel(rom.material, BearingGeometry(width=W_REF, speed=1.0, interference=rom.interference),
                       rom.meta["mesh_level"], rom.options)
    old = rom.sample_data
    keep = old["cell_index"][(old["cell_vm"] > 0) | (old["cell_indicator"] > 0)]
    cells = np.union1d(np.flatnonzero(xi > 0), keep)
    data = extract(ref, cells, old["film_index"], old["contact_index"])
    data["cell_weight"] = xi[cells]
    for key in ("cell_vm", "cell_indicator"):
        flag = np.zeros(ref.space.n_elements)
        flag[old["cell_index"]] = old[key]
        data[key] = flag[cells]
    data["film_weight"], data["contact_weight"] = old["film_weight"], old["contact_weight"]
    a = {k: v for k, v in rom.arrays.items() if not k.startswith("s_")}
    a.update({f"s_{k}": v for k, v in data.items()})
    meta = dict(rom.meta, ecsw=dict(rom.meta["ecsw"], variant=label))
    return ReducedModel(meta, a)


def truncated(rom: ReducedModel, r_u: int, r_p: int) -> ReducedModel:
    """The model on the first r_u / r_p modes of each block, with the same sampled elements and
    weights (an ECSW fit on a basis also fits its leading sub-basis: its rows are a subset of
    the fitted ones).  For error-against-size studies."""
    if not (1 <= r_u <= rom.r_u and 1 <= r_p <= rom.r_p):
        raise ParameterError(f"truncation ({r_u}, {r_p}) outside 1 ... ({rom.r_u}, {rom.r_p})")
    a = dict(rom.arrays)
    cols = np.concatenate([np.arange(r_u), rom.r_u + np.arange(r_p)])
    a["V"] = np.ascontiguousarray(rom.V[:, cols])
    a["train_q"] = np.ascontiguousarray(a["train_q"][:, cols])
    for name in ("backing", "inflow", "outflow"):
        a[f"qoi_{name}_grad"] = a[f"qoi_{name}_grad"][:r_u]
        a[f"qoi_{name}_p"] = a[f"qoi_{name}_p"][:r_p]
    meta = dict(rom.meta, r_u=int(r_u), r_p=int(r_p), size=[int(r_u), int(r_p)], tol=None,
                truncated_from=[rom.r_u, rom.r_p])
    return ReducedModel(meta, a)


def unreduced(rom: ReducedModel) -> ReducedModel:
    """The same basis without hyper-reduction: every cell with weight 1 (what --no-hyper trains)."""
    from ..fom.bearing import BearingModel

    mat = rom.material
    ref = BearingModel(mat, BearingGeometry(width=W_REF, speed=1.0, interference=rom.interference),
                       rom.meta["mesh_level"], rom.options)
    old = rom.sample_data
    n = ref.space.n_elements
    band = old["contact_index"]
    data = extract(ref, np.arange(n), old["film_index"], band)
    data["cell_weight"] = np.ones(n)
    for key in ("cell_vm", "cell_indicator"):
        flag = np.zeros(n)
        flag[old["cell_index"]] = old[key]
        data[key] = flag
    data["film_weight"], data["contact_weight"] = old["film_weight"], old["contact_weight"]
    a = {k: v for k, v in rom.arrays.items() if not k.startswith("s_")}
    a.update({f"s_{k}": v for k, v in data.items()})
    meta = dict(rom.meta, hyper=False, ecsw={"tolerance": None, "residual": 0.0, "states": 0})
    return ReducedModel(meta, a)
