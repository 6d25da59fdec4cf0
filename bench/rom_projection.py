"""Benchmark of the reduced model's Galerkin projection (``rom.reduced.BlockBases.project``)
against the stacked-element baseline it replaced, on one term's sampled elements.

    python bench/rom_projection.py --rom ROM.nc [--term cells] [--repeat 7]

Baseline (the previous implementation, kept here as the reference): per block pair, the
stacked product K_e V_e (n_el, m_i, r_j), then one GEMM with the stacked element bases
(n_el m_i, r_i)^T; the residual as one GEMV over the stacked element rows.  The new path
scatters those rows onto the distinct local DOFs first, contracts an off-diagonal block on its
narrow side first, and uses one GEMV / GEMM on the distinct rows.  One thread (as the online
solve).  Prints a table: median ms over ``--repeat`` runs, ratio to the baseline in the same
process, and the largest difference relative to the baseline's largest entry.
"""

from __future__ import annotations

import argparse
import os
import sys

import numba
import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from surrogate import median_time  # noqa: E402

from porosurrogate.rom import load_rom  # noqa: E402


def stacked(bases, Re, Ke, r, single):
    """The baseline: (sum_e V_e^T r_e, sum_e V_e^T K_e V_e or None) over the stacked element rows."""
    rhat = np.zeros(r)
    for loc, cols, Ve in zip(bases.local, bases.cols, bases.Ve):
        n, m, rb = Ve.shape
        if m:
            rhat[cols] = Ve.reshape(n * m, rb).T @ Re[:, loc].reshape(n * m)
    if Ke is None:
        return rhat, None
    Ves = [v.astype(np.float32) for v in bases.Ve] if single else bases.Ve
    Kd = Ke.astype(np.float32) if single else Ke
    K = np.zeros((r, r))
    for loc_i, cols_i, Vi in zip(bases.local, bases.cols, Ves):
        for loc_j, cols_j, Vj in zip(bases.local, bases.cols, Ves):
            if Vi.shape[1] and Vj.shape[1]:
                n, m = Vi.shape[:2]
                KV = np.matmul(Kd[:, loc_i, loc_j], Vj)
                K[cols_i, cols_j] = Vi.reshape(n * m, -1).T @ KV.reshape(n * m, -1)
    return rhat, K


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rom", required=True, help="reduced model file (porosurrogate train-rom)")
    ap.add_argument("--term", default="cells", choices=("cells", "film", "contact"))
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    rom = load_rom(args.rom)
    a = rom.arrays
    _, op = rom.operator(a["train_kappa"][0], a["train_width"][0], a["train_speed"][0])
    Re, Ke = op._local(args.term, op.state(a["train_q"][0]), True)
    bases = op.Ve[args.term]
    print(f"{args.rom}: term {args.term}, {op.active[args.term].size} sampled elements, r = {op.r} "
          f"({rom.r_u} + {rom.r_p}); distinct local rows u {bases.V_rows[0].shape[0]}, p {bases.V_rows[1].shape[0]} "
          f"of {sum(v.shape[0] * v.shape[1] for v in bases.Ve)} stacked")
    print(f"{'product':<22} {'baseline ms':>12} {'new ms':>8} {'ratio':>7} {'max rel diff':>13}")
    numba.set_num_threads(1)
    with threadpool_limits(limits=1, user_api="blas"):
        bases.project(Re, Ke, op.r, True)  # compile the scatter, make the float32 copies
        for label, K, single in (("residual", None, False), ("tangent float64", Ke, False),
                                 ("tangent float32", Ke, True)):
            new = bases.project(Re, K, op.r, single)
            ref = stacked(bases, Re, K, op.r, single)
            k = 0 if K is None else 1
            diff = np.abs(new[k] - ref[k]).max() / np.abs(ref[k]).max()
            t_ref = 1e3 * median_time(lambda K=K, single=single: stacked(bases, Re, K, op.r, single), args.repeat)
            t_new = 1e3 * median_time(lambda K=K, single=single: bases.project(Re, K, op.r, single), args.repeat)
            print(f"{label:<22} {t_ref:12.2f} {t_new:8.2f} {t_new / t_ref:7.2f} {diff:13.1e}")


if __name__ == "__main__":
    main()
