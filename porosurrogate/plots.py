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
    for k, r in zip(sweep.kappas, sweep.results):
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
