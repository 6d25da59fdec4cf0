"""The loads' POD projection floor: the full model's QoIs at the best approximation of each test
state in a reduced model's basis, beside the reduced model's own QoI errors.

    python bench/rom_qoi_floor.py ROM.nc [TEST.nc]

For every converged test point (default ``datasets/bearing_test.nc``), the recorded state x
(nondimensional, ``rom.basis.states_from_dataset``) is projected onto the basis V in two inner
products: the Euclidean one (x* = V Vᵀx, the p and u fields' floor of docs/rom.md, section 7) and
the POD's own, with the contact band's displacements weighted by the model's ``band_weight``
(the p block stays Euclidean).  ``fom.qoi.compute_qoi`` of the full model at x* is compared
with its value at x (which reproduces the dataset's recorded QoIs; the script checks it to 1e-9),
and the reduced model's solve at the same point with the recorded QoIs.  Prints a table of the
relative errors (median / max, %) of the four loads, the total load and the peak pressure, and
the absolute errors of the two fluid load fractions.
"""

from __future__ import annotations

import sys

import numpy as np

LOADS = ("fluid_load_bs", "solid_load_bs", "fluid_load_ls", "solid_load_ls", "total_load", "peak_pressure")
FRACTIONS = ("fluid_load_fraction_bs", "fluid_load_fraction_ls")


def qoi_errors(q: dict, true: dict) -> list:
    """Relative errors of LOADS, then absolute errors of FRACTIONS."""
    return ([abs(q[n] - true[n]) / abs(true[n]) for n in LOADS]
            + [abs(q[n] - true[n]) for n in FRACTIONS])


def projections(rom, fm, x: np.ndarray) -> dict:
    """{inner product: projection of the state x onto rom.V}."""
    from porosurrogate.rom.basis import band_weights

    nu, ru = rom.n_u, rom.r_u
    euclid = rom.V @ (rom.V.T @ x)
    weight = band_weights(nu, np.unique(fm.film_surface.nodes2), float(rom.meta.get("band_weight", 1.0)))
    Vu = rom.V[:nu, :ru]
    weighted = euclid.copy()
    weighted[:nu] = Vu @ np.linalg.lstsq(weight[:, None] * Vu, weight * x[:nu], rcond=None)[0]
    return {"projection (Euclidean)": euclid, "projection (band-weighted)": weighted}


def main(argv=None) -> int:
    from porosurrogate.fom.newton import ConvergenceError
    from porosurrogate.fom.qoi import compute_qoi
    from porosurrogate.rom import load_rom
    from porosurrogate.rom.basis import states_from_dataset
    from porosurrogate.snapshots.store import open_dataset

    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print(__doc__.splitlines()[3].strip(), file=sys.stderr)
        return 2
    rom = load_rom(argv[0])
    ds = open_dataset(argv[1] if len(argv) > 1 else "datasets/bearing_test.nc")
    ok = np.flatnonzero(ds["status"].values == 0)
    X = states_from_dataset(ds, ok, rom.length, rom.stress)
    rows: dict = {}
    for j, i in enumerate(ok):
        k, w, om = (float(ds[c].values[i]) for c in ("kappa", "width", "speed"))
        fm = rom.full_model(w, om, k)
        true = compute_qoi(fm, X[:, j])
        recorded = {n: float(ds[n].values[i]) for n in LOADS}
        worst = max(abs(true[n] - recorded[n]) / abs(recorded[n]) for n in LOADS)
        if worst > 1e-9:
            raise SystemExit(f"test sample {int(ds['sample'].values[i])}: the recorded state's QoIs differ from the "
                             f"recorded QoIs by {worst:.1e} (another FOM revision?)")
        for name, xs in projections(rom, fm, X[:, j]).items():
            rows.setdefault(name, []).append(qoi_errors(compute_qoi(fm, xs), true))
        try:
            err = qoi_errors(rom.solve(k, w, om).qoi, true)
        except ConvergenceError:  # a point the reduced model does not answer: left out of its row
            err = [np.nan] * (len(LOADS) + len(FRACTIONS))
        rows.setdefault("reduced model", []).append(err)
        print(f"\r  {j + 1}/{ok.size}", end="", file=sys.stderr)
    print(file=sys.stderr)
    print(f"QoI errors on {ok.size} test points, model {argv[0]} (basis {rom.r_u} + {rom.r_p}), median / max "
          "(relative, %; fractions absolute)")
    print("| state | " + " | ".join(LOADS + FRACTIONS) + " |")
    print("|---" * (1 + len(LOADS) + len(FRACTIONS)) + "|")
    for name, err in rows.items():
        e = np.array(err)
        med, mx = np.nanmedian(e, axis=0), np.nanmax(e, axis=0)
        cells = [f"{100 * a:.3g} / {100 * b:.3g}" for a, b in zip(med[:len(LOADS)], mx[:len(LOADS)])]
        cells += [f"{a:.2g} / {b:.2g}" for a, b in zip(med[len(LOADS):], mx[len(LOADS):])]
        print(f"| {name} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
