"""Figures of the reduced model (matplotlib, Agg backend)."""

from __future__ import annotations

import numpy as np


def plot_singular_values(rom, path: str) -> None:
    """Normalised singular values of the u and p snapshot blocks, truncation marked (a clustered
    model: each local model's, the first one solid)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..commands.common import atomic_write

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    members = getattr(rom, "members", [rom])
    for j, m in enumerate(members):  # a clustered model: every local model's decay
        for key, r, c in (("sv_u", m.r_u, "C0"), ("sv_p", m.r_p, "C1")):
            s = np.asarray(m.arrays[key], float)
            ax.semilogy(np.arange(1, s.size + 1), s / s[0], "o-", ms=3, color=c, alpha=1.0 if j == 0 else 0.35,
                        label=f"{key[3:]} ({r} modes kept)" if j == 0 else None)
            if j == 0:
                ax.axvline(r, color=c, ls=":", lw=1)
    ax.set_xlabel("mode")
    ax.set_ylabel("singular value / first")
    what = (f"{len(members)} local PODs of {rom.meta['cluster_size']}" if len(members) > 1
            else f"POD of {rom.meta['n_train']}")
    ax.set_title(f"{what} snapshots ({rom.meta['mesh_level']} mesh)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)
