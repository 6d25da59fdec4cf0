"""Figures (matplotlib, Agg backend): relaxation histories and permeability sweeps.

Every function writes a PNG atomically (temporary name, then rename).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .commands.common import atomic_write  # noqa: E402


def save(fig, path: str) -> None:
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=130, bbox_inches="tight", format="png"))
    plt.close(fig)


def plot_relaxation(result, path: str) -> None:
    """Paper Fig. 3: bottom pressure, solid stress on top and bottom (kPa) and settlement vs time."""
    h = result.history
    t = h["time"]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(t, h["bottom_pressure"] / 1e3, label="fluid pressure, bottom (BS)")
    ax.plot(t, h["top_solid_stress"] / 1e3, label="solid stress, top (TS)")
    ax.plot(t, h["bottom_solid_stress"] / 1e3, label="solid stress, bottom (BS)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("stress, pressure [kPa] (compression +)")
    ax2 = ax.twinx()
    ax2.plot(t, h["top_displacement"] * 1e6, "k--", lw=1, label="top settlement")
    ax2.set_ylabel("top settlement [um]")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="best", fontsize=8)
    cfg = result.config
    ax.set_title(f"{cfg.test}-relaxation, kappa = {cfg.material.kappa:.2g} m$^2$")
    ax.grid(alpha=0.3)
    save(fig, path)


def plot_relaxation_sweep(sweep, path: str) -> None:
    """Paper Fig. 4: settlement (a) and bottom pressure (b) against time for each permeability."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for k, r in zip(sweep.kappas, sweep.results, strict=True):
        t = r.history["time"][1:]
        a.semilogx(t, r.history["top_displacement"][1:] * 1e6, label=f"{k:.0e}")
        b.semilogx(t, r.history["bottom_pressure"][1:] / 1e3)
    a.set_xlabel("time [s]")
    a.set_ylabel("top settlement [um]")
    b.set_xlabel("time [s]")
    b.set_ylabel("fluid pressure, bottom [kPa]")
    a.legend(title="kappa [m$^2$]", fontsize=7)
    for ax in (a, b):
        ax.grid(alpha=0.3)
    save(fig, path)


_AXIS_LABEL = {"kappa": "permeability $\\kappa$ [m$^2$]", "width": "bearing width $w$ [mm]",
               "speed": "rotation speed $\\Omega$ [rad/s]"}
_AXIS_SCALE = {"kappa": 1.0, "width": 1e3, "speed": 1.0}  # width shown in mm


def plot_design_map(model, m: dict, path: str) -> None:
    """Design-space map: filled contours of the QoI's mean, labelled contour lines of the peak
    pressure's median [kPa], hatching where the 95 % interval is wider than the threshold, the
    extrapolation region outlined, a fluid load fraction's level 1 dotted where the map crosses
    it (beyond it the solid load is tensile), training points (filled: within an eighth of the third
    parameter's range of the slice) and failed samples marked."""
    import numpy as np
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from .surrogate import transforms as tf

    x, y = m["x"], m["y"]
    X = m["x_values"] * _AXIS_SCALE[x]
    Y = m["y_values"] * _AXIS_SCALE[y]
    fig, ax = plt.subplots(figsize=(7.6, 5.4))
    cf = ax.contourf(X, Y, m["mean"], levels=16, cmap="viridis")
    cb = fig.colorbar(cf, ax=ax)
    cb.set_label(f"{m['qoi']} [{m['units']}] (GP mean)")
    kpa = m["contour"] / 1e3 if m["contour_units"] == "Pa" else m["contour"]
    cs = ax.contour(X, Y, kpa, levels=8, colors="white", linewidths=0.8)
    ax.clabel(cs, fontsize=7, fmt="%.3g")
    if m["uncertain"].any():
        ax.contourf(X, Y, m["uncertain"].astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
    if m["extrapolation"].any():
        ax.contour(X, Y, m["extrapolation"].astype(float), levels=[0.5], colors="red", linewidths=1.2,
                   linestyles="--")
    # a fluid load fraction above 1 is a tensile solid load on that surface (docs/theory.md, QoIs)
    above_one = m["qoi"].startswith("fluid_load_fraction") and np.nanmin(m["mean"]) < 1.0 < np.nanmax(m["mean"])
    if above_one:
        ax.contour(X, Y, m["mean"], levels=[1.0], colors="black", linewidths=1.0, linestyles=":")
    third, value = m["third"], m["third_value"]
    names = ("kappa", "width", "speed")
    train = {p: model.train_inputs_[p] for p in names}
    failed = {p: model.failed_inputs_[p] for p in names}
    feat = lambda d: tf.features(d["kappa"], d["width"], d["speed"], model.bounds_, "log")  # noqa: E731
    col = names.index(third)
    slice_pos = feat({p: np.array([value if p == third else model.bounds_[p][0]]) for p in names})[0, col]
    near = np.abs(feat(train)[:, col] - slice_pos) <= 0.125
    ax.scatter(train[x][~near] * _AXIS_SCALE[x], train[y][~near] * _AXIS_SCALE[y], s=9, c="0.75",
               edgecolors="0.3", linewidths=0.4, zorder=3)
    ax.scatter(train[x][near] * _AXIS_SCALE[x], train[y][near] * _AXIS_SCALE[y], s=26, c="white",
               edgecolors="black", linewidths=0.8, zorder=4)
    if failed["kappa"].size:
        ax.scatter(failed[x] * _AXIS_SCALE[x], failed[y] * _AXIS_SCALE[y], s=50, marker="x", c="red",
                   linewidths=1.6, zorder=5)
    for name, setter in ((x, ax.set_xscale), (y, ax.set_yscale)):
        if name != "width":
            setter("log")
    ax.set_xlabel(_AXIS_LABEL[x])
    ax.set_ylabel(_AXIS_LABEL[y])
    shown = value * _AXIS_SCALE[third]
    tunit = {"kappa": "m$^2$", "width": "mm", "speed": "rad/s"}[third]
    low = getattr(model, "low_", None)
    trained = (f"{model.mesh_level_} mesh GP, {model.n_train} training samples" if low is None else
               f"co-kriging to the {model.mesh_level_} mesh: {model.n_train} {model.mesh_level_} samples shown, "
               f"+ {low.n_train} {low.mesh_level_}")
    ax.set_title(f"{m['qoi']} at {third} = {shown:.3g} {tunit} ({trained})", fontsize=9)
    thr = (f"{m['threshold']:g}" if m["threshold_kind"] == "absolute" else f"{m['threshold']:.0%} of the mean")
    handles = [
        Line2D([], [], color="0.4", lw=0.8, label="peak pressure [kPa], GP median (white lines)"),
        Patch(facecolor="none", edgecolor="black", hatch="///", label=f"95 % interval wider than {thr}"),
        Line2D([], [], color="red", ls="--", label="extrapolation region"),
        Line2D([], [], ls="", marker="o", mfc="white", mec="black", label="training samples near this slice"),
        Line2D([], [], ls="", marker="o", mfc="0.75", mec="0.3", ms=4, label="other training samples (projected)"),
        Line2D([], [], ls="", marker="x", c="red", label="failed samples (projected)"),
    ]
    if above_one:
        handles.append(Line2D([], [], color="black", ls=":", label="fraction 1 (beyond: solid load tensile)"))
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.13), ncol=2, frameon=False)
    save(fig, path)


def plot_parity(dataset, indices, pred: dict, report: dict, path: str) -> None:
    """Parity plot: the model's answer against the full model's per QoI, with 95 % bars where
    the model gives intervals, and the QoI's median / max relative error in each panel."""
    import numpy as np

    names = list(report["qoi"])
    ncol = 4
    nrow = -(-len(names) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.1 * ncol, 2.9 * nrow), squeeze=False)
    for ax, q in zip(axes.ravel()[:len(names)], names, strict=True):
        y = np.asarray(dataset[q].values, float)[indices]
        p = pred[q]
        m = np.asarray(p["mean"], float)
        if "lower95" in p:
            lo = np.clip(m - p["lower95"], 0, None)
            hi = np.clip(p["upper95"] - m, 0, None)
            finite = np.isfinite(lo) & np.isfinite(hi)
            ax.errorbar(y[finite], m[finite], yerr=[lo[finite], hi[finite]], fmt="o", ms=3, lw=0.8,
                        capsize=1.5, color="C0")
            ax.plot(y[~finite], m[~finite], "s", ms=3, color="C3")
        else:
            ax.plot(y, m, "o", ms=3, color="C0")
        both = np.concatenate([y, m])
        lo_, hi_ = both.min(), both.max()
        ax.plot([lo_, hi_], [lo_, hi_], "k-", lw=0.6)
        if np.all(both > 0) and hi_ / lo_ > 20:
            from matplotlib.ticker import NullFormatter

            ax.set_xscale("log")
            ax.set_yscale("log")
            for a in (ax.xaxis, ax.yaxis):
                a.set_minor_formatter(NullFormatter())
        for a in (ax.xaxis, ax.yaxis):
            a.get_offset_text().set_fontsize(6)
        e = report["qoi"][q]
        ax.set_title(f"{q}\nmedian {e['median_rel_error']:.2%}, max {e['max_rel_error']:.2%}", fontsize=8)
        ax.set_xlabel(f"FOM [{e['units']}]", fontsize=7)
        ax.set_ylabel(f"{report['model']} [{e['units']}]", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle(f"{report['model']} against the full model: {report['n_test']} test samples "
                 f"({report['mesh_level']} mesh)", fontsize=10)
    fig.tight_layout()
    save(fig, path)
