"""Benchmark of the reduced model (issue 14) on a training and a test dataset: accuracy against
the full model's recorded QoIs and fields, beside the POD projection floor, the GP surrogate
and a non-intrusive POD + GP-interpolation baseline of the fields; online time and its split;
speed-ups; error indicator; error against basis size with and without hyper-reduction.

    python bench/rom.py --train datasets/bearing_train.nc --test datasets/bearing_test.nc \
        [--rom ROM.nc] [--fom N] [--sizes 8,16,32] [--plot bench/rom_error_vs_size.png] [--json out.json]

Prints tables; ``--fom N`` re-solves the full model cold and seeded at N test points (slow).
The POD + GP baseline lives here, not in the package (non-intrusive: the POD coefficients of
the training snapshots regressed on (log10(kappa/Omega), w, log10 Omega) by one scikit-learn
GP with a Matern-5/2 ARD kernel + white noise, as EZyRB does).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from porosurrogate.rom import load_rom, train_rom
from porosurrogate.rom.basis import projection_error, states_from_dataset
from porosurrogate.rom.model import QOI_MAIN, scaled_parameters
from porosurrogate.rom.train import truncated, unreduced
from porosurrogate.rom.validation import field_errors, fom_resolve, spearman
from porosurrogate.snapshots.store import open_dataset

FRACTIONS = ("fluid_load_fraction_bs", "fluid_load_fraction_ls")


def rel_err(pred, true):
    return np.abs(pred - true) / np.maximum(np.abs(true), 1e-300)


def solve_all(rom, ds, idx, label):
    sols, t0 = [], time.perf_counter()
    for n, i in enumerate(idx):
        k, w, om = (float(ds[c].values[i]) for c in ("kappa", "width", "speed"))
        try:
            sols.append(rom.solve(k, w, om))
        except Exception as exc:  # a failure is a result: report it
            print(f"  {label}: sample {int(ds['sample'].values[i])} failed: {str(exc)[:160]}", file=sys.stderr)
            sols.append(None)
        print(f"\r  {label}: {n + 1}/{len(idx)} ({time.perf_counter() - t0:.0f} s)", end="", file=sys.stderr)
    print(file=sys.stderr)
    return sols


def qoi_errors(sols, ds, idx):
    out = {}
    total = np.asarray(ds["total_load"].values, float)[idx]
    for name in QOI_MAIN + FRACTIONS:
        true = np.asarray(ds[name].values, float)[idx]
        pred = np.array([s.qoi[name] if s is not None else np.nan for s in sols])
        if name in FRACTIONS:
            out[name] = np.abs(pred - true)
        else:
            out[name] = rel_err(pred, true)
            out[name + "/total"] = np.abs(pred - true) / np.abs(total)
    return out


def fields_of(sols, rom, ds, idx):
    ok = [j for j, s in enumerate(sols) if s is not None]
    fe = field_errors(rom, ds, idx[ok], [sols[j] for j in ok])
    full = {"p": np.full(len(idx), np.nan), "u": np.full(len(idx), np.nan)}
    for key in full:
        full[key][ok] = fe[key]
    return full


def pod_gp_baseline(rom, train, test, tr_idx, te_idx):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    def z(ds, idx):
        return scaled_parameters(ds["kappa"].values[idx], ds["width"].values[idx], ds["speed"].values[idx],
                                 rom.bounds)

    Q = rom.arrays["train_q"]
    mu, sd = Q.mean(axis=0), Q.std(axis=0) + 1e-300
    kern = ConstantKernel(1.0) * Matern(length_scale=[0.3] * 3, length_scale_bounds=(1e-2, 1e2), nu=2.5) \
        + WhiteKernel(1e-4, (1e-10, 1e-1))
    gp = GaussianProcessRegressor(kern, normalize_y=False, n_restarts_optimizer=3, random_state=0)
    gp.fit(z(train, tr_idx), (Q - mu) / sd)
    Qp = gp.predict(z(test, te_idx)) * sd + mu
    X = rom.V @ Qp.T
    nu = rom.n_u
    p_true = np.asarray(test["p"].values, float)[te_idx]
    u_true = np.asarray(test["u"].values, float)[te_idx].reshape(len(te_idx), -1)
    ep = np.linalg.norm(X[nu:].T * rom.stress - p_true, axis=1) / np.linalg.norm(p_true, axis=1)
    eu = np.linalg.norm(X[:nu].T * rom.length - u_true, axis=1) / np.linalg.norm(u_true, axis=1)
    return {"p": ep, "u": eu}


def gp_surrogate(train, test, te_idx):
    from porosurrogate.surrogate import Surrogate

    s = Surrogate(features="mobility", restarts=2).fit(train)
    pred = s.predict(test["kappa"].values[te_idx], test["width"].values[te_idx], test["speed"].values[te_idx])
    out = {}
    for name in QOI_MAIN + FRACTIONS:
        true = np.asarray(test[name].values, float)[te_idx]
        p = np.asarray(pred[name]["mean"], float)
        out[name] = np.abs(p - true) if name in FRACTIONS else rel_err(p, true)
    return out


def fmt(a, pct=True):
    a = np.asarray(a, float)
    if np.all(np.isnan(a)):
        return "-"
    f = 100.0 if pct else 1.0
    u = " %" if pct else ""
    return f"{np.nanmedian(a) * f:.3g} / {np.nanmax(a) * f:.3g}{u}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", required=True)
    ap.add_argument("--test", required=True)
    ap.add_argument("--rom", help="a trained model file (default: train one with the default settings)")
    ap.add_argument("--ecsw-tol", type=float, default=None)
    ap.add_argument("--fom", type=int, default=0, help="re-solve the FOM cold and seeded at this many test points")
    ap.add_argument("--sizes", default="", help="basis sizes per block for the error-vs-size study, e.g. 8,16,32")
    ap.add_argument("--size-points", type=int, default=0, help="test points in the size study (0 = all)")
    ap.add_argument("--no-unreduced", action="store_true", help="skip the --no-hyper model (slow online)")
    ap.add_argument("--no-gp", action="store_true", help="skip the GP surrogate of the QoIs")
    ap.add_argument("--unreduced-points", type=int, default=0,
                    help="test points for the no-hyper model in the main table (0 = all)")
    ap.add_argument("--only-sizes", action="store_true", help="only the error-vs-size study")
    ap.add_argument("--plot", default="")
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    train, test = open_dataset(a.train), open_dataset(a.test)
    tr_idx = np.flatnonzero(train["status"].values == 0)
    te_idx = np.flatnonzero(test["status"].values == 0)
    res = {"train": a.train, "test": a.test, "n_train": int(tr_idx.size), "n_test": int(te_idx.size)}
    if a.rom:
        rom = load_rom(a.rom)
    else:
        kw = {} if a.ecsw_tol is None else {"ecsw_tol": a.ecsw_tol}
        rom = train_rom(train, **kw)
    res["offline_seconds"] = rom.meta["offline_seconds"] if not a.rom else None
    print(f"reduced model: basis u {rom.r_u} + p {rom.r_p}; sampled {rom.sampled_elements}; "
          f"ECSW {rom.meta['ecsw']}; offline {rom.meta['offline_seconds']:.0f} s")
    if a.only_sizes:
        return size_study(a, rom, test, te_idx, res)
    # projection floor
    Xte = states_from_dataset(test, te_idx, rom.length, rom.stress)
    nu = rom.n_u
    floor = {"u": projection_error(rom.V[:nu, :rom.r_u], Xte[:nu]), "p": projection_error(rom.V[nu:, rom.r_u:], Xte[nu:])}
    sols = solve_all(rom, test, te_idx, "ROM (ECSW)")
    err = qoi_errors(sols, test, te_idx)
    fe = fields_of(sols, rom, test, te_idx)
    models = {"ROM (ECSW)": (err, fe)}
    if not a.no_unreduced:
        rom_u = unreduced(rom)
        ui = np.arange(te_idx.size) if not a.unreduced_points else np.linspace(
            0, te_idx.size - 1, a.unreduced_points).round().astype(int)
        sols_u = [None] * te_idx.size
        for j, so in zip(ui, solve_all(rom_u, test, te_idx[ui], "ROM (no hyper)"), strict=True):
            sols_u[j] = so
        eu_ = qoi_errors(sols_u, test, te_idx)
        fu_ = fields_of(sols_u, rom_u, test, te_idx)
        models[f"ROM (no hyper, {ui.size} points)"] = (eu_, fu_)
        both = [j for j in ui if sols[j] is not None and sols_u[j] is not None]
        res["hyper_vs_nohyper_same_points"] = {"n": len(both), "p_median_hyper": float(np.median(fe["p"][both])),
                                               "p_median_nohyper": float(np.median(fu_["p"][both]))}
        print(f"(same {len(both)} points: p median ECSW {np.median(fe['p'][both]) * 100:.2f} %, no hyper "
              f"{np.median(fu_['p'][both]) * 100:.2f} %, floor {np.median(floor['p'][both]) * 100:.2f} %)")
    base = pod_gp_baseline(rom, train, test, tr_idx, te_idx)
    models["POD + GP (fields)"] = ({}, base)
    if not a.no_gp:
        models["GP surrogate (QoIs)"] = (gp_surrogate(train, test, te_idx), {})
    # tables
    names = list(QOI_MAIN) + list(FRACTIONS)
    print(f"\nQoI error on {te_idx.size} test points, median / max (relative; fractions absolute)")
    print("| model | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for label, (e, _) in models.items():
        if e:
            print(f"| {label} | " + " | ".join(fmt(e[n], n not in FRACTIONS) for n in names) + " |")
    print("\nLoad errors relative to the total load, median / max")
    loads = [n for n in QOI_MAIN if n.endswith(("_bs", "_ls"))]
    for label, (e, _) in models.items():
        if e and loads[0] + "/total" in e:
            print(f"| {label} | " + " | ".join(fmt(e[n + '/total']) for n in loads) + " |")
    print("\nField error (relative nodal l2), median / max")
    print("| model | p | u |\n|---|---|---|")
    print(f"| POD projection floor | {fmt(floor['p'])} | {fmt(floor['u'])} |")
    for label, (_, f) in models.items():
        if f:
            print(f"| {label} | {fmt(f['p'])} | {fmt(f['u'])} |")
    good = [s for s in sols if s is not None]
    online = np.array([s.online_time for s in good])
    split = {k: float(np.median([s.timing[k] for s in good])) for k in good[0].timing}
    rec = np.asarray(test["wall_time"].values, float)[te_idx]
    ind = np.array([s.error_indicator if s is not None else np.nan for s in sols])
    okm = np.isfinite(ind)  # the failed points (NaN errors) are left out
    true_err = np.full(ind.size, np.nan)
    true_err[okm] = np.nanmax(np.vstack([err[n][okm] for n in QOI_MAIN]), axis=0)
    print(f"\nonline time per solve (QoIs included): median {np.median(online) * 1e3:.1f} ms, max "
          f"{online.max() * 1e3:.1f} ms; split (medians) " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in split.items()))
    print(f"reduced Newton iterations: median {np.median([s.newton['iterations'] for s in good]):.0f}, "
          f"max {max(s.newton['iterations'] for s in good)}; failures {len(sols) - len(good)}")
    print(f"recorded FOM time (median) {np.median(rec):.1f} s -> speedup {np.median(rec) / np.median(online):.0f}")
    print(f"indicator Spearman vs max main-QoI relative error: {spearman(ind[okm], true_err[okm]):.2f}; "
          f"vs p field error: {spearman(ind[okm], fe['p'][okm]):.2f}")
    res.update({"online_time": float(np.median(online)), "online_split": split, "fom_recorded": float(np.median(rec)),
                "speedup": float(np.median(rec) / np.median(online)),
                "indicator_spearman": spearman(ind[okm], true_err[okm]),
                "floor": {k: v.tolist() for k, v in floor.items()},
                "models": {lab: {"qoi": {n: np.asarray(v).tolist() for n, v in e.items()},
                                 "fields": {n: np.asarray(v).tolist() for n, v in f.items()}}
                           for lab, (e, f) in models.items()},
                "sampled_elements": rom.sampled_elements, "basis": [rom.r_u, rom.r_p]})
    if a.fom:
        sel = np.linspace(0, te_idx.size - 1, a.fom).round().astype(int)  # spread over the test set
        pts = te_idx[sel]
        fr = fom_resolve(rom, test, pts, online)
        print(f"FOM at {len(pts)} test points: cold median {fr['fom_cold_time']:.1f} s (speedup {fr['speedup_cold']:.0f}), "
              f"seeded median {fr['fom_seeded_time']:.1f} s (speedup {fr['speedup_seeded']:.0f}); seed: {fr['fom_seed']}")
        res["fom"] = fr
    if a.sizes:
        size_study(a, rom, test, te_idx, res)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1, default=float)
    return 0


def size_study(a, rom, test, te_idx, res):
    nu = rom.n_u
    sizes = [int(s) for s in a.sizes.split(",")] if a.sizes else []
    sub = te_idx if not a.size_points else te_idx[np.linspace(0, te_idx.size - 1, a.size_points).round().astype(int)]
    Xs = states_from_dataset(test, sub, rom.length, rom.stress)
    study = []
    for n in sizes + [None]:
        ru, rp = (rom.r_u, rom.r_p) if n is None else (min(n, rom.r_u), min(n, rom.r_p))
        rh = rom if n is None else truncated(rom, ru, rp)
        row = {"r_u": ru, "r_p": rp,
               "floor_p": projection_error(rom.V[nu:, rom.r_u:rom.r_u + rp], Xs[nu:]).tolist(),
               "floor_u": projection_error(rom.V[:nu, :ru], Xs[:nu]).tolist()}
        for lab, m in (("hyper", rh), ("nohyper", None if a.no_unreduced else unreduced(rh))):
            if m is None:
                continue
            ss = solve_all(m, test, sub, f"size {ru}+{rp} {lab}")
            e = qoi_errors(ss, test, sub)
            f = fields_of(ss, m, test, sub)
            row[lab] = {"p": f["p"].tolist(), "u": f["u"].tolist(),
                        "qoi": np.nanmax(np.vstack([e[q] for q in QOI_MAIN]), axis=0).tolist()}
        study.append(row)
        print(f"size {ru}+{rp}: p floor {fmt(row['floor_p'])}; u floor {fmt(row['floor_u'])}; " + "; ".join(
            f"{lab} p {fmt(row[lab]['p'])} u {fmt(row[lab]['u'])} qoi {fmt(row[lab]['qoi'])}"
            for lab in ("hyper", "nohyper") if lab in row), flush=True)
    res["size_study"] = study
    if a.plot:
        plot_study(study, a.plot)
    if a.json and a.only_sizes:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1, default=float)
    return 0


def plot_study(study, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = [s["r_u"] + s["r_p"] for s in study]
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    med = lambda v: float(np.nanmedian(v))  # noqa: E731
    axs[0].semilogy(r, [med(s["floor_p"]) for s in study], "k--", label="POD projection (p)")
    axs[0].semilogy(r, [med(s["hyper"]["p"]) for s in study], "o-", label="ROM, ECSW (p)")
    if "nohyper" in study[0]:
        axs[0].semilogy(r, [med(s["nohyper"]["p"]) for s in study], "s-", label="ROM, no hyper (p)")
    axs[0].semilogy(r, [med(s["floor_u"]) for s in study], "k:", label="POD projection (u)")
    axs[0].semilogy(r, [med(s["hyper"]["u"]) for s in study], "o-", label="ROM, ECSW (u)")
    axs[0].set_title("field error (median over test points)")
    axs[0].set_ylabel("relative nodal l2 error")
    axs[1].set_ylabel("relative error")
    axs[1].semilogy(r, [med(s["hyper"]["qoi"]) for s in study], "o-", label="ROM, ECSW")
    if "nohyper" in study[0]:
        axs[1].semilogy(r, [med(s["nohyper"]["qoi"]) for s in study], "s-", label="ROM, no hyper")
    axs[1].set_title("QoI error: max over loads and peak p (median)")
    for ax in axs:
        ax.set_xlabel("reduced dimension r_u + r_p")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
