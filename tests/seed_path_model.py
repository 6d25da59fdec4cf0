"""A campaign model whose results depend on the seed it is handed (test helper, not a test module).

The confined-compression cube (a real full-order solve, Newton started from the seed's
state) plus a *memory* that carries the chain's history:

    memory = log10(kappa / 1 m^2) + memory_of_the_seed / 2      (cold start: no second term)

stored as the last entry of the state ``x`` (what the runner hands to the next sample as its
seed) and reported as the QoI ``memory``, with the seed's permeability as ``seed_kappa``
(0 for a cold start).  A seed from the wrong sample, a cold start where a seeded one was due,
or a seed that is not the stored state shows in these QoIs at order one, where the cube's own
QoIs do not depend on the seed beyond Newton's tolerance.

``far``: a seeded solve whose seed has more than ``far`` times the sample's kappa raises
``ConvergenceError`` (as a far neighbour can make the bearing's Newton iteration diverge);
cold solves never fail.

Registered as model "seed-path" by the tests that use it (``register``), so that
``store.combine`` finds its QoI units.  Workers import this module by name (the tests folder
is on ``sys.path`` of pytest and of the spawned pool/dask processes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from porosurrogate.snapshots.models import ConfinedCompressionModel


@dataclass
class SeedPathModel(ConfinedCompressionModel):
    far: float = math.inf
    name: str = "seed-path"

    QOIS = {
        **ConfinedCompressionModel.QOIS,
        "memory": ("1", "log10 kappa plus half the seed's memory (the chain's history)"),
        "seed_kappa": ("m2", "permeability of the seed (0: cold start)"),
    }

    def solve(self, point: dict, initial=None):
        seed_memory, seed_kappa, guess = 0.0, 0.0, None
        if initial is not None:
            x = np.asarray(initial.x, float)
            seed_memory, seed_kappa, guess = float(x[-1]), float(initial.kappa), x[:-1]
            if seed_kappa > self.far * point["kappa"]:
                from porosurrogate.fom.newton import ConvergenceError

                raise ConvergenceError(f"continuation step 1 (from the neighbour at kappa = {seed_kappa:.3g}): "
                                       f"diverged", [1.0])
        res = super().solve(point, guess)
        memory = math.log10(point["kappa"]) + 0.5 * seed_memory
        res.x = np.append(res.x, memory)
        res.qoi.update(memory=memory, seed_kappa=seed_kappa)
        return res


def expected_memory(kappa, seeded_from):
    """The memory QoI implied by the recursion for given seeds (seeded_from[i] = -1: cold)."""
    kappa = np.asarray(kappa, float)
    out = {}

    def mem(i):
        if i not in out:
            s = int(seeded_from[i])
            out[i] = math.log10(kappa[i]) + (0.0 if s < 0 else 0.5 * mem(s))
        return out[i]

    return np.array([mem(i) for i in range(len(kappa))])


def register(monkeypatch):
    from porosurrogate.snapshots import models

    monkeypatch.setitem(models.MODELS, "seed-path", SeedPathModel)
