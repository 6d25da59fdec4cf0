"""Homotopy paths in the design space: the campaign's retry of a failed seeded solve.

A seeded solve goes from a converged neighbour straight to the sample (``model.solve(point,
initial)``; the bearing falls back to a log kappa continuation at the sample's width and
speed).  When that fails, ``homotopy`` walks the straight line from the seed's point to the
sample's in the design coordinates

    c = (log10 kappa [m^2], width [m], log10 speed [rad/s], interference [m])

(the design's own scales: log in kappa and speed, linear in width), solving at each
intermediate point from the last converged state: a step that converges lets the next one
double (up to ``max_step``), a failed one is halved.  If a step below ``min_step`` (as a
fraction of the whole path) fails, the path stops there with ``PathError``: the steady branch
followed from the seed turns back (a limit point) or ends between the last converged point and
the next, or Newton's iteration cannot follow it.

Steps use ``model.path_step(point, initial)`` when the model has one (one Newton solve from
``initial`` at ``point``, no fallback, returning an object with ``.x`` and ``.stats``; the
bearing's), else ``model.solve``.  The last state is then handed to ``model.solve(point,
initial)`` for the model's own result (QoIs, fields); started from a converged state at the
same point it takes no Newton step.  Works for any campaign model (``snapshots.models``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

NAMES = ("kappa", "width", "speed", "interference")
LOG = (True, False, True, False)


class PathError(RuntimeError):
    """No path from the seed reached the sample; ``reached`` is the fraction of the way done
    (0 = no step converged), ``point`` the design point reached (SI) and ``state`` the last
    converged state there (a ``campaign.Seed``; the seed itself if no step converged)."""

    def __init__(self, message: str, reached: float, point: dict, steps: list, state=None):
        super().__init__(message)
        self.reached, self.point, self.steps, self.state = reached, point, steps, state


@dataclass
class PathInfo:
    """What a homotopy did: ``steps`` [(fraction t, converged?, Newton iterations, seconds)],
    the seed's ``origin`` index, the Newton iterations of all steps and of the final solve, and
    the fraction of the way ``reached``."""

    origin: int
    steps: list = field(default_factory=list)
    newton_iterations: int = 0
    reached: float = 0.0  # fraction of the way converged so far

    def summary(self) -> str:
        ok = sum(s[1] for s in self.steps)
        return f"{ok} of {len(self.steps)} steps converged"


def coordinates(point: dict) -> np.ndarray:
    """Design coordinates (log10 kappa, width, log10 speed, interference) of a point (SI).

    Raises ValueError for a non-positive or non-finite kappa or speed (no path to such a point)."""
    out = []
    for name, log in zip(NAMES, LOG, strict=True):
        v = float(point[name])
        if not math.isfinite(v) or (log and v <= 0):
            raise ValueError(f"{name} = {v:g} has no design coordinate")
        out.append(math.log10(v) if log else v)
    return np.array(out)


def point_at(c: np.ndarray) -> dict:
    """The design point (SI) of design coordinates ``c`` (inverse of ``coordinates``)."""
    return {name: float(10.0 ** v if log else v) for name, log, v in zip(NAMES, LOG, c, strict=True)}


def _fmt(point: dict) -> str:
    return (f"kappa={point['kappa']:.3g} m2, width={point['width'] * 1e3:.3g} mm, "
            f"speed={point['speed']:.3g} rad/s")


def _iterations(res) -> int:
    stats = res.stats if isinstance(res.stats, dict) else vars(res.stats)
    return int(stats.get("newton_iterations", stats.get("iterations", 0)))


def homotopy(model, seed, point: dict, *, first_step: float = 0.25, max_step: float = 0.5,
             min_step: float = 1.0 / 32, deadline: float | None = None, clock=time.perf_counter,
             info: PathInfo | None = None):
    """Solve ``point`` by the straight path from ``seed`` (a ``campaign.Seed``: converged state
    ``x`` at its own kappa, width, speed, interference); returns (result of ``model.solve``,
    ``PathInfo``).

    ``first_step``, ``max_step``, ``min_step``: fractions of the whole path (first, largest and
    smallest step); ``deadline``: a ``clock()`` time [s] after which no new step starts (the
    campaign stops a running step by its own timeout: ``SampleTimeout``, and the ``SystemError``
    it becomes inside compiled code, are passed on, never taken for a failed step); ``info``: a
    ``PathInfo`` to fill as the path goes (read it after a timeout).  Raises ``PathError`` when a
    step below ``min_step`` fails or the deadline passes, ``ValueError`` if a point has no design
    coordinates."""
    from .campaign import SampleTimeout, Seed

    c0 = coordinates({n: getattr(seed, n) for n in NAMES})
    c1 = coordinates(point)
    own_step = getattr(model, "path_step", None)
    step_fn = own_step or model.solve
    if info is None:
        info = PathInfo(origin=seed.index)
    t, h, state = 0.0, min(first_step, 1.0), seed
    last_error = ""
    while t < 1.0:
        if deadline is not None and clock() > deadline:
            reached = point_at(c0 + t * (c1 - c0))
            raise PathError(f"path retry from sample {seed.index}: out of time at {t:.3g} of the way "
                            f"({_fmt(reached)}), {info.summary()}", t, reached, info.steps, state)
        t_new = min(1.0, t + h)
        if 1.0 - t_new < 0.25 * h:
            t_new = 1.0
        q = point_at(c1 if t_new == 1.0 else c0 + t_new * (c1 - c0))
        t0 = clock()
        try:
            res = step_fn(q, state)
        except (SampleTimeout, SystemError):
            raise
        except Exception as exc:  # a failed step (ConvergenceError, ...): halve it
            info.steps.append((t_new, False, -1, clock() - t0))
            last_error = " ".join(f"{type(exc).__name__}: {exc}".split())
            if t_new - t <= min_step:
                reached = point_at(c0 + t * (c1 - c0))
                where = (f"converged to {t:.3g} of the way ({_fmt(reached)})" if t > 0 else
                         "no step converged")
                raise PathError(
                    f"path retry from sample {seed.index}: {where}, {info.summary()}; a step of {t_new - t:.2g} "
                    f"beyond did not converge: the branch from the seed likely has a limit point (fold) there "
                    f"(last step: {last_error[:300]})", t, reached, info.steps, state) from None
            h = 0.5 * (t_new - t)
            continue
        it = _iterations(res)
        info.steps.append((t_new, True, it, clock() - t0))
        info.newton_iterations += it
        t, h = t_new, min(2.0 * (t_new - t), max_step)
        info.reached = t
        state = Seed(x=np.asarray(res.x, float), index=seed.index, **q)
    if own_step is None:  # the last step was the model's own solve at the point
        return res, info
    res = model.solve(point, state)  # the model's own result, from the converged state at the point
    info.newton_iterations += _iterations(res)
    return res, info
