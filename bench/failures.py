"""Failed bearing samples of a campaign: rerun, tangent diagnosis, other paths.

    python bench/failures.py --dataset datasets/bearing_train.nc                # every failed sample
    python bench/failures.py --dataset datasets/bearing_train.nc --samples 52 --timeout 300
    python bench/failures.py --dataset /tmp/ds/bearing_default_train.nc --run-dir /tmp/ds/retry_train.run \\
        --paths rerun,seed

For each failed sample i of the dataset (status 1), with its chain predecessor j (the last
converged sample before i in its chain's order, which seeded the campaign's attempt):

``rerun``     what the campaign did first: ``solve_bearing(..., initial=<state of j>)`` (direct
              Newton, then its log kappa fallback), success, seconds, Newton iterations and the
              tail of the last residual history;
``diagnose``  the smallest singular value sigma_min of the tangent (free DOFs; inverse iteration
              on K^T K with double-precision PARDISO factors of K and K^T) and the Newton step
              |dx|_inf / |x|_inf, at the seed (converged, its own point), at the last state the
              rerun converged (its kappa, the sample's width and speed) and at the iterate where it
              stalled.  A fold shows as sigma_min falling by decades toward the stall while the
              Newton step there grows to O(|x|) and more;
``seed``      ``paths.homotopy`` from j, first step the whole way: what ``run_chain`` now does
              for the bearing (the straight line in (log10 kappa, w, log10 Omega), steps halved
              on failure down to 1/32 of the way, doubled after a success up to 1/2);
``nearest``   the same (first step 1/4) from the nearest converged sample of the dataset (unit
              cube of the design coordinates) other than j;
``width``     from j: first width alone (kappa, Omega of j), then speed, then kappa (three legs);
``speed``     from j: speed, then width, then kappa.

The states come from the dataset's fields (u, p) or, for a dataset without fields, from the run
folder's records (``--run-dir``; each ok record keeps its state x).  Each attempt has the time
budget ``--timeout`` [s] (a path: all its legs together).  Prints a table per sample; ``--json``
writes everything.  Run it with one BLAS thread (OMP_NUM_THREADS=1) beside other jobs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from types import SimpleNamespace

import numpy as np

PATHS = ("rerun", "diagnose", "seed", "nearest", "width", "speed")


def chain_predecessor(ds, i: int) -> int | None:
    """The last converged sample before i in the order of i's chain (decreasing kappa; ties by
    width, speed, index: ``design.chains``); None if there is none."""
    chain = np.asarray(ds["chain"].values)
    members = np.flatnonzero(chain == chain[i])
    k, w, s = (np.asarray(ds[v].values, float) for v in ("kappa", "width", "speed"))
    order = members[np.lexsort((members, s[members], w[members], -k[members]))]
    status = np.asarray(ds["status"].values)
    pred = None
    for j in order:
        if j == i:
            return pred
        if status[j] == 0:
            pred = int(j)
    return pred


def nearest_converged(ds, i: int, exclude=()) -> int | None:
    """The converged sample nearest to i in the unit cube of (log10 kappa, w, log10 Omega)."""
    b = {p: tuple(float(v) for v in ds.attrs[f"bounds_{p}"]) for p in ("kappa", "width", "speed")}
    u = np.column_stack([
        (np.log10(ds["kappa"].values) - math.log10(b["kappa"][0])) / math.log10(b["kappa"][1] / b["kappa"][0]),
        (ds["width"].values - b["width"][0]) / (b["width"][1] - b["width"][0]),
        (np.log10(ds["speed"].values) - math.log10(b["speed"][0])) / math.log10(b["speed"][1] / b["speed"][0])])
    d = np.linalg.norm(u - u[i], axis=1)
    d[np.asarray(ds["status"].values) != 0] = np.inf
    d[list(exclude)] = np.inf
    j = int(np.argmin(d))
    return None if not np.isfinite(d[j]) else j


class States:
    """Nondimensional states x = [u/L, p/G] of converged samples: from the dataset's fields or
    from the run folder's records."""

    def __init__(self, ds, run_dir: str | None, stress: float):
        self.ds, self.run_dir, self.stress = ds, run_dir, stress

    def __call__(self, j: int) -> np.ndarray:
        if "u" in self.ds:
            from porosurrogate.rom.basis import states_from_dataset

            return states_from_dataset(self.ds, [j], 1e-3, self.stress)[:, 0]
        if not self.run_dir:
            raise SystemExit("the dataset has no fields: give --run-dir with the campaign's records")
        from porosurrogate.snapshots import store

        rec = store.read_sample(store.sample_path(self.run_dir, int(self.ds["sample"].values[j])))
        if rec["x"] is None:
            raise SystemExit(f"run folder record of sample {j} has no state")
        return np.asarray(rec["x"], float)


def point_of(ds, j: int) -> dict:
    return {v: float(ds[v].values[j]) for v in ("kappa", "width", "speed", "interference")}


def fmt_point(p: dict) -> str:
    return f"k={p['kappa']:.3g} w={p['width'] * 1e3:.2f}mm W={p['speed']:.2f}"


# ---------------------------------------------------------------------------- tangent
def sigma_min(K, iters: int = 40, rtol: float = 1e-3) -> float:
    """Smallest singular value of the sparse matrix K: inverse iteration on K^T K with
    double-precision factors of K and K^T (a fixed start vector)."""
    from porosurrogate.fom.linsolve import make_solver

    A = make_solver("auto", "double")
    A.factorize(K)
    B = make_solver("auto", "double")
    B.factorize(K.T.tocsr())
    v = np.random.default_rng(0).standard_normal(K.shape[0])
    v /= np.linalg.norm(v)
    s_old = None
    s = float("nan")
    for _ in range(iters):
        w = A.solve(B.solve(v))
        nw = float(np.linalg.norm(w))
        v = w / nw
        s = 1.0 / math.sqrt(nw)
        if s_old is not None and abs(s - s_old) < rtol * s:
            break
        s_old = s
    return s


def tangent_check(fom, x: np.ndarray, kappa: float) -> dict:
    """At state x of the fom model (its width, speed) and kappa: residual norm, sigma_min of the
    tangent and the Newton step |dx|_inf / |x|_inf (double-precision solve)."""
    from porosurrogate.fom.linsolve import make_solver

    fom.set_kappa(kappa)
    fom.set_wall(fom.delta_target)
    prob = fom.problem
    r, K = prob.evaluate(x, want_matrix=True)
    rf = r[prob.free]
    S = make_solver("auto", "double")
    S.factorize(K)
    dx = S.solve(-rf)
    return {"residual": float(np.linalg.norm(rf)), "sigma_min": sigma_min(K),
            "step": float(np.abs(dx).max() / max(np.abs(x).max(), 1e-300))}


def fom_model(point: dict, mesh: str):
    from porosurrogate.fom import bearing
    from porosurrogate.params import BearingGeometry, preset

    mat = preset("bearing", kappa=point["kappa"])
    geo = BearingGeometry(width=point["width"], speed=point["speed"], interference=point["interference"])
    return bearing.BearingModel(mat, geo, mesh)


# ---------------------------------------------------------------------------- attempts
def rerun(point: dict, seed_point: dict, x0: np.ndarray, mesh: str, timeout: float) -> dict:
    """The campaign's seeded attempt, with the converged and stalled states it passed through."""
    from porosurrogate.fom import bearing
    from porosurrogate.fom.newton import ConvergenceError
    from porosurrogate.snapshots.campaign import SampleTimeout, call_with_timeout

    fom = fom_model(point, mesh)
    prob, newton = fom.problem, fom.newton
    last = {"converged": None, "iterate": None, "current": None}
    evaluate = prob.evaluate

    def tracked_evaluate(x, want_matrix=True, sample=None):
        out = evaluate(x, want_matrix=want_matrix, sample=sample)
        if want_matrix:
            last["current"] = (fom.kappa, x.copy())  # an accepted Newton iterate
        return out

    def tracked_newton(x, solver, label, stats, final=True):
        try:
            x = newton(x, solver, label, stats, final)
        except ConvergenceError:
            if "jump to" not in label:  # the stall: the last failed step short of the jump to the target
                last["iterate"] = last["current"]
            raise
        last["converged"] = (fom.kappa, x.copy())
        return x

    prob.evaluate, fom.newton = tracked_evaluate, tracked_newton
    t0 = time.perf_counter()
    out = {"attempt": "rerun"}
    try:
        sol = call_with_timeout(lambda: bearing.solve_bearing(
            fom.material, fom.geometry, mesh, initial=SimpleNamespace(x=x0, kappa=seed_point["kappa"]), model=fom),
            timeout)
        out.update(ok=True, iterations=sol.stats["newton_iterations"], tail="")
    except ConvergenceError as exc:
        out.update(ok=False, iterations=-1, tail=", ".join(f"{h:.2e}" for h in exc.history[-4:]),
                   message=str(exc)[-240:])
    except SampleTimeout:
        out.update(ok=False, iterations=-1, tail="", message=f"timeout {timeout:g} s")
    out["seconds"] = time.perf_counter() - t0
    prob.evaluate, fom.newton = evaluate, newton
    out["fom"], out["last"] = fom, last
    return out


def legs(kind: str, p0: dict, p1: dict) -> list[dict]:
    """End points of the legs of a path from p0 to p1 ("seed"/"nearest": one straight leg)."""
    if kind == "width":
        a = dict(p0, width=p1["width"])
        return [a, dict(a, speed=p1["speed"]), p1]
    if kind == "speed":
        a = dict(p0, speed=p1["speed"])
        return [a, dict(a, width=p1["width"]), p1]
    return [p1]


def path(model, kind: str, origin: int, p0: dict, x0: np.ndarray, p1: dict, timeout: float,
         first_step: float = 0.25) -> dict:
    """``paths.homotopy`` along the legs of ``kind`` from sample ``origin`` (state x0 at p0)."""
    from porosurrogate.snapshots import paths
    from porosurrogate.snapshots.campaign import SampleTimeout, Seed, call_with_timeout

    t0 = time.perf_counter()
    seed = Seed(x=x0, index=origin, **p0)
    out = {"attempt": f"{kind} from {origin}", "ok": False, "legs": []}
    info = paths.PathInfo(origin=origin)
    try:
        for end in legs(kind, p0, p1):
            left = timeout - (time.perf_counter() - t0)
            if left <= 0:
                raise SampleTimeout()
            info = paths.PathInfo(origin=origin)
            try:
                res, _ = call_with_timeout(lambda: paths.homotopy(model, seed, end, info=info,
                                                                  first_step=first_step), left)
            except paths.PathError as exc:
                out["legs"].append({"to": fmt_point(end), "reached": exc.reached, "at": fmt_point(exc.point),
                                    "steps": len(exc.steps), "iterations": info.newton_iterations})
                out["stall"] = {"point": exc.point, "state": exc.state}
                raise
            out["legs"].append({"to": fmt_point(end), "reached": 1.0, "steps": len(info.steps),
                                "iterations": info.newton_iterations})
            seed = Seed(x=np.asarray(res.x, float), index=origin, **end)
        out["ok"] = True
    except paths.PathError:
        pass
    except SampleTimeout:
        out["legs"].append({"to": "", "reached": info.reached, "at": "timeout", "steps": len(info.steps),
                            "iterations": info.newton_iterations})
    out["seconds"] = time.perf_counter() - t0
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="datasets/bearing_train.nc")
    p.add_argument("--run-dir", default=None, help="the campaign's run folder (states, for a dataset without fields)")
    p.add_argument("--samples", type=int, nargs="*", default=None, help="sample indices (default: every failed one)")
    p.add_argument("--timeout", type=float, default=600.0, help="budget of each attempt [s] (default 600)")
    p.add_argument("--paths", default="rerun,diagnose,seed,nearest",
                   help=f"comma-separated, of {','.join(PATHS)} (default rerun,diagnose,seed,nearest)")
    p.add_argument("--json", default=None, help="write the results as JSON")
    args = p.parse_args(argv)
    todo = [s.strip() for s in args.paths.split(",") if s.strip()]
    bad = set(todo) - set(PATHS)
    if bad:
        p.error(f"unknown --paths {sorted(bad)}: allowed {','.join(PATHS)}")

    from porosurrogate.params import preset
    from porosurrogate.snapshots.models import BearingModel
    from porosurrogate.snapshots.store import open_dataset

    ds = open_dataset(args.dataset)
    mesh = str(ds.attrs["mesh_level"])
    states = States(ds, args.run_dir, preset("bearing").shear_modulus)
    model = BearingModel(mesh=mesh)
    status = np.asarray(ds["status"].values)
    samples = args.samples if args.samples is not None else np.flatnonzero(status == 1).tolist()
    print(f"# {args.dataset} ({mesh}), load average {os.getloadavg()[0]:.1f}, timeout {args.timeout:g} s per attempt")
    results = []
    for i in samples:
        p1 = point_of(ds, i)
        j = chain_predecessor(ds, i)
        print(f"\nsample {i}: {fmt_point(p1)}; chain predecessor {j}"
              + (f" ({fmt_point(point_of(ds, j))})" if j is not None else ""), flush=True)
        rows = []
        if j is None:
            print("  no converged predecessor: skipped")
            continue
        p0, x0 = point_of(ds, j), states(j)
        if "rerun" in todo:
            r = rerun(p1, p0, x0, mesh, args.timeout)
            rows.append(r)
            print(f"  rerun: {'ok' if r['ok'] else 'FAILED'} in {r['seconds']:.0f} s, residual tail [{r['tail']}]"
                  + ("" if r["ok"] else f"\n    {r.get('message', '')}"), flush=True)
            if "diagnose" in todo and not r["ok"]:
                fom, last = r.pop("fom"), r.pop("last")
                checks = [("seed (own point)", fom_model(p0, mesh), x0, p0["kappa"])]
                if last["converged"] is not None:
                    checks.append((f"last converged (k={last['converged'][0]:.3e})", fom, last["converged"][1],
                                   last["converged"][0]))
                if last["iterate"] is not None:
                    checks.append((f"stall iterate (k={last['iterate'][0]:.3e})", fom, last["iterate"][1],
                                   last["iterate"][0]))
                r["diagnosis"] = []
                for label, f, x, k in checks:
                    d = tangent_check(f, x, k)
                    r["diagnosis"].append({"state": label, **d})
                    print(f"    {label:36s} residual {d['residual']:.2e}  sigma_min {d['sigma_min']:.2e}  "
                          f"|dx|/|x| {d['step']:.2e}", flush=True)
            r.pop("fom", None)
            r.pop("last", None)
        for kind in ("seed", "nearest", "width", "speed"):
            if kind not in todo:
                continue
            origin, q0, y0 = j, p0, x0
            if kind == "nearest":
                k = nearest_converged(ds, i)
                if k is None or k == j:
                    k = nearest_converged(ds, i, exclude=[j])
                origin, q0, y0 = k, point_of(ds, k), states(k)
            r = path(model, kind, origin, q0, y0, p1, args.timeout, first_step=1.0 if kind == "seed" else 0.25)
            rows.append(r)
            legs_s = "; ".join(f"-> {leg['to']}: {leg['reached']:.3g} of the way"
                               + (f" (stalled at {leg['at']})" if leg["reached"] < 1 else "")
                               + f", {leg['steps']} steps, {leg['iterations']} its" for leg in r["legs"])
            print(f"  path {r['attempt']}: {'REACHED' if r['ok'] else 'not reached'} in {r['seconds']:.0f} s: {legs_s}",
                  flush=True)
            if "diagnose" in todo and not r["ok"] and r.get("stall", {}).get("state") is not None:
                st = r["stall"]
                q = dict(st["point"])
                r["diagnosis"] = []
                for label, pt, x in ((f"path origin {origin} (own point)", q0, y0),
                                     ("path: last converged", q, np.asarray(st["state"].x, float))):
                    d = tangent_check(fom_model(pt, mesh), x, pt["kappa"])
                    r["diagnosis"].append({"state": label, **d})
                    print(f"    {label:36s} residual {d['residual']:.2e}  sigma_min {d['sigma_min']:.2e}  "
                          f"|dx|/|x| {d['step']:.2e}", flush=True)
            r.pop("stall", None)
        results.append({"sample": int(i), "point": p1, "predecessor": j, "attempts": rows})
    print("\n| sample | κ [m²] | w [mm] | Ω [rad/s] | " + " | ".join(
        a for a in ("rerun", "seed", "nearest", "width", "speed") if a in todo) + " |")
    for res in results:
        cells = []
        for a in ("rerun", "seed", "nearest", "width", "speed"):
            if a not in todo:
                continue
            row = next((r for r in res["attempts"] if r["attempt"].split()[0] == a), None)
            if row is None:
                cells.append("-")
            elif row["ok"]:
                cells.append(f"ok {row['seconds']:.0f} s")
            else:
                reach = min((leg["reached"] for leg in row.get("legs", [])), default=None)
                cells.append(f"failed {row['seconds']:.0f} s" + ("" if reach is None else f" (t={reach:.2f})"))
        pt = res["point"]
        print(f"| {res['sample']} | {pt['kappa']:.3g} | {pt['width'] * 1e3:.2f} | {pt['speed']:.2f} | "
              + " | ".join(cells) + " |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
