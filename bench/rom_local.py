"""Experiment: local POD bases.  For each test point, a reduced model without hyper-reduction
trained on the K training samples nearest to it (all K snapshots in each block, K + K modes),
against the global model (its own basis, with and without its ECSW sample) at the same point.

    python bench/rom_local.py --rom ROM.nc --train TRAIN.nc --test TEST.nc --k 32,48 \
        [--points 1,4,7] [--workers 2] [--clusters C | --trained LOCAL.nc]

``--clusters C``: instead of a model per test point, C models trained once (what a model of
local bases would do offline): k-means (seeded) of the training samples' scaled parameters, each
cluster's basis the K training samples nearest to its centre (the balls overlap), each test
point solved by the model of the nearest centre.

``--trained LOCAL.nc``: the model of local bases that ``train-rom --clusters`` wrote (with its
ECSW samples), against the global model with its ECSW sample, every test point; the floor is
that of the answering member's basis (the nearest centre's, or the fallback's that answered).

Distance: the reduced model's scaled parameters (log10(kappa/speed), width, log10 speed in the
unit cube of the training bounds), the metric its Newton start uses.  Per point and model: the
p field's relative L2 error, its projection floor on that model's basis, and the relative
errors of the six main QoIs; then the median and maximum over the points each model answers.

(Not in the package: a local model is trained per query here, ~1-2 min on the coarse mesh; it
measures whether a basis of the nearest snapshots lowers the Galerkin error, the question a
clustered local-basis model, trained offline, would be built on.)
"""

from __future__ import annotations

import argparse
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache

import numpy as np

NAMES = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure")


@lru_cache(maxsize=1)
def _load(rom_path, train_path, test_path):
    """(global model, training set, test set), once per worker process."""
    from porosurrogate.rom import load_rom
    from porosurrogate.snapshots.store import open_dataset

    return load_rom(rom_path), open_dataset(train_path), open_dataset(test_path)


def _scaled_training(tr, bounds):
    """(converged training positions, their scaled parameters)."""
    from porosurrogate.rom.model import scaled_parameters

    ok = np.flatnonzero(np.asarray(tr["status"].values) == 0)
    return ok, scaled_parameters(tr["kappa"].values[ok], tr["width"].values[ok], tr["speed"].values[ok], bounds)


def _test_point(glob, te, i):
    """(kappa, width, speed, nondimensional true state) of test sample i."""
    from porosurrogate.rom.basis import states_from_dataset

    k, w, s = (float(te[c].values[i]) for c in ("kappa", "width", "speed"))
    return k, w, s, states_from_dataset(te, [i], glob.length, glob.stress)[:, 0]


def _errors(rom, sol, x, te, i):
    V, nu = rom.V, rom.n_u
    p = x[nu:]
    floor = np.linalg.norm(V[nu:] @ (V.T @ x) - p) / np.linalg.norm(p)
    if sol is None:
        return floor, np.nan, {n: np.nan for n in NAMES}
    ep = np.linalg.norm(V[nu:] @ sol.q - p) / np.linalg.norm(p)
    return floor, ep, {n: abs(sol.qoi[n] / float(te[n].values[i]) - 1) for n in NAMES}


def _solve(rom, k, w, s):
    try:
        return rom.solve(k, w, s)
    except Exception:  # a failed reduced solve is a result here (counted, not raised)
        return None


def run_point(args):
    rom_path, train_path, test_path, i, ks = args
    from porosurrogate.rom import train_rom
    from porosurrogate.rom.model import scaled_parameters
    from porosurrogate.rom.train import unreduced

    glob, tr, te = _load(rom_path, train_path, test_path)
    k, w, s, x = _test_point(glob, te, i)
    out = {}
    for label, rom in (("global", glob), ("global unreduced", unreduced(glob))):
        out[label] = _errors(rom, _solve(rom, k, w, s), x, te, i)
    ok, z = _scaled_training(tr, glob.bounds)
    z0 = scaled_parameters([k], [w], [s], glob.bounds)[0]
    order = ok[np.argsort(np.linalg.norm(z - z0, axis=1))]
    for K in ks:
        rom = train_rom(tr, tol=None, size=(K, K), hyper=False, progress=False, indices=np.sort(order[:K]))
        out[f"local K={K}"] = _errors(rom, _solve(rom, k, w, s), x, te, i)
    return i, k / s, out


def run_cluster(args):
    rom_path, train_path, test_path, owned, members, K, label = args
    from porosurrogate.rom import train_rom

    glob, tr, te = _load(rom_path, train_path, test_path)
    rom = train_rom(tr, tol=None, size=(K, K), hyper=False, progress=False, indices=np.sort(members))
    out = []
    for i in owned:
        k, w, s, x = _test_point(glob, te, i)
        out.append((i, label, _errors(rom, _solve(rom, k, w, s), x, te, i)))
    return out


@lru_cache(maxsize=1)
def _load_trained(path):
    from porosurrogate.rom import load_rom

    return load_rom(path)


def run_trained(args):
    rom_path, train_path, test_path, trained_path, i = args
    glob, _, te = _load(rom_path, train_path, test_path)
    local = _load_trained(trained_path)
    k, w, s, x = _test_point(glob, te, i)
    out = {"global": _errors(glob, _solve(glob, k, w, s), x, te, i)}
    sol = _solve(local, k, w, s)
    member = local.answering_model(k, w, s) if sol is None else sol.model  # a fallback cluster's, if it answered
    out[f"local C={len(local.members)} K={local.meta['cluster_size']}"] = _errors(member, sol, x, te, i)
    return i, k / s, out


def clustered(a, ks, pts, pool):
    """{test position: {label: errors}} of the C cluster models per K."""
    from porosurrogate.rom.clustered import cluster_layout
    from porosurrogate.rom.model import scaled_parameters

    glob, tr, te = _load(a.rom, a.train, a.test)
    ok, z = _scaled_training(tr, glob.bounds)
    zt = scaled_parameters(te["kappa"].values[pts], te["width"].values[pts], te["speed"].values[pts], glob.bounds)
    jobs = []
    for K in ks:
        centres, near = cluster_layout(z, a.clusters, K, seed=0)  # the centres do not depend on K
        owner = np.argmin(np.linalg.norm(zt[:, None] - centres[None], axis=2), axis=1)
        for c in range(a.clusters):
            members = ok[near[c]]
            mine = [pts[j] for j in np.flatnonzero(owner == c)]
            if mine:
                jobs.append((a.rom, a.train, a.test, mine, members, K, f"C={a.clusters} K={K}"))
    res = {}
    for rows in pool.map(run_cluster, jobs):
        for i, label, err in rows:
            res.setdefault(i, {})[label] = err
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rom", required=True, help="the global reduced model (train-rom)")
    ap.add_argument("--train", required=True)
    ap.add_argument("--test", required=True)
    ap.add_argument("--k", default="32,48", help="local basis sizes (nearest samples)")
    ap.add_argument("--points", default=None, help="test positions (default: every converged one)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--clusters", type=int, default=0, help="C > 0: C cluster models instead of one per point")
    ap.add_argument("--trained", default="", help="a model of local bases (train-rom --clusters) to evaluate")
    a = ap.parse_args()
    from porosurrogate.snapshots.store import open_dataset

    ks = [int(v) for v in a.k.split(",")]
    te = open_dataset(a.test)
    pts = ([int(v) for v in a.points.split(",")] if a.points
           else np.flatnonzero(np.asarray(te["status"].values) == 0).tolist())
    # spawn: the parent has loaded the reduced model (OpenMP) before the clustered jobs start
    with ProcessPoolExecutor(a.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        if a.trained:
            results = sorted(pool.map(run_trained, [(a.rom, a.train, a.test, a.trained, i) for i in pts]))
        elif a.clusters:
            res = clustered(a, ks, pts, pool)
            mob = te["kappa"].values / te["speed"].values
            results = [(i, float(mob[i]), res[i]) for i in pts]
        else:
            results = sorted(pool.map(run_point, [(a.rom, a.train, a.test, i, ks) for i in pts]))
    labels = list(results[0][2])
    print("p field relative L2 error [%] (projection floor on that model's basis); largest main-QoI error [%]")
    print("%4s %9s " % ("pt", "k/Om") + " ".join("%30s" % lab for lab in labels))
    table = {lab: [] for lab in labels}
    for i, mob, out in results:
        cells = []
        for lab in labels:
            floor, ep, qe = out[lab]
            qmax = max(qe.values())
            table[lab].append((floor, ep, qmax, qe))
            cells.append("%30s" % ("fail (floor %.2f)" % (100 * floor) if np.isnan(ep)
                                   else "%6.2f (%5.2f) qoi %7.2f" % (100 * ep, 100 * floor, 100 * qmax)))
        print("%4d %9.2e " % (i, mob) + " ".join(cells))
    print()
    print("%-18s %8s %14s %14s %14s  %s" % ("model", "answered", "p median/max", "floor med/max",
                                           "QoI-max median", "per-QoI median / max [%]"))
    for lab in labels:
        rows = table[lab]
        good = [r for r in rows if np.isfinite(r[1])]
        fl = np.array([r[0] for r in rows])
        ep = np.array([r[1] for r in good])
        qm = np.array([r[2] for r in good])
        per = " ".join("%s %.2f/%.1f" % (n, 100 * np.median([r[3][n] for r in good]), 100 * max(r[3][n] for r in good))
                       for n in NAMES)
        print("%-18s %5d/%-2d %6.2f/%6.2f %6.2f/%6.2f %14.2f  %s" % (lab, len(good), len(rows), 100 * np.median(ep),
              100 * ep.max(), 100 * np.median(fl), 100 * fl.max(), 100 * np.median(qm), per))


if __name__ == "__main__":
    main()
