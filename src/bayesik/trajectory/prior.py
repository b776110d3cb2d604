"""The prior that links frames: each coordinate an integrated Wiener process.

Coordinate ``j``'s ``order``-th derivative is white noise of spectral density
``s[j]`` (Särkkä & Solin 2019, "Applied stochastic differential equations",
ch. 6 and 12):

- ``order = 1``, *Wiener velocity*: the velocity is a random walk, and the
  posterior mean of a linear-Gaussian model is a cubic smoothing spline;
- ``order = 2``, *Wiener acceleration*: the acceleration is a random walk, and
  the posterior mean a quintic spline.

Both are Markov in the state ``(q, q', ..., q^(order))`` of every coordinate,
so a Kalman/RTS smoother is exact for them where the observations are linear.
Angles are real-valued trajectories (unwrapped); the markers' likelihood is
2 pi-periodic in them, the prior is not, so a trajectory does not jump by 2 pi.

The state of a frame is stored derivative-major and scaled by the frame
interval ``dt``: ``x = (q, dt q', dt^2 q'', ...)``, each a block of ``d``
coordinates, so that every matrix below is O(1) whatever the frame rate; the
spectral density is then ``s dt^(2 order + 1)`` (:attr:`scaled`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ORDERS = (1, 2)

INITIAL_SD = (10.0, 100.0, 10_000.0)
"""Prior sd of the first frame's coordinates (m or rad) and of their first and
second derivatives (per s, per s^2): vague next to any human movement."""

EVIDENCE_SKIP_FRAMES = 10
"""Models of different order are compared by the evidence of the frames after
the first ``EVIDENCE_SKIP_FRAMES`` observed ones given those, so that the
vague first state (whose size differs between orders) drops out once those
frames have fixed it."""


@dataclass(frozen=True)
class SmoothnessPrior:
    """An integrated Wiener process per coordinate, its smoothness learned.

    Parameters
    ----------
    order : 1 or 2
        The derivative that is white noise (1: Wiener velocity, 2: Wiener
        acceleration), or ``"evidence"`` for whichever the data prefer.
    """

    order: int | str = 1

    def __post_init__(self):
        if self.order not in ORDERS + ("evidence",):
            raise ValueError(f"order must be 1, 2 or 'evidence', got {self.order!r}")

    def statement(self) -> str:
        """What the prior is, in words (for a run's ``config.json``)."""
        which = {
            1: "integrated Wiener process of order 1 "
            "(white-noise acceleration: cubic-spline prior)",
            2: "integrated Wiener process of order 2 (white-noise jerk: quintic-spline prior)",
            "evidence": "integrated Wiener process of order 1 or 2, whichever the Laplace "
            f"evidence of frames after the first {EVIDENCE_SKIP_FRAMES} prefers",
        }[self.order]
        return (
            f"{which}, one per coordinate, its spectral density and a constant marker "
            "noise sd set by type-II maximum likelihood (Laplace evidence); first state "
            f"N(0, sd {INITIAL_SD[0]:g}, {INITIAL_SD[1]:g}/s, {INITIAL_SD[2]:g}/s^2)"
        )


def transition(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit-interval transition ``A1`` and unit-density process covariance ``Q1``.

    For the scaled state ``(q, dt q', ...)`` of one coordinate: ``A1[i, k] =
    1 / (k - i)!`` and ``Q1[i, k] = 1 / ((2 order + 1 - i - k) (order - i)! (order - k)!)``;
    the process covariance of a coordinate with density ``s`` over one frame is
    ``s dt^(2 order + 1) Q1``.

    Examples
    --------
    >>> a, q = transition(1)
    >>> a.tolist(), q.round(4).tolist()
    ([[1.0, 1.0], [0.0, 1.0]], [[0.3333, 0.5], [0.5, 1.0]])
    """
    size = order + 1
    a = np.zeros((size, size))
    q = np.zeros((size, size))
    for i in range(size):
        for k in range(size):
            if k >= i:
                a[i, k] = 1.0 / math.factorial(k - i)
            q[i, k] = 1.0 / (
                (2 * order + 1 - i - k) * math.factorial(order - i) * math.factorial(order - k)
            )
    return a, q


def scaled_density(density, order: int, dt_s: float):
    """Spectral density (units^2 / s^(2 order + 1)) in the scaled state's units."""
    return density * dt_s ** (2 * order + 1)


def initial_sd(order: int, dt_s: float, n_coords: int, first_sd=None) -> np.ndarray:
    """Prior sd of the scaled first state, (order + 1) * n_coords, derivative-major;
    ``first_sd`` (n_coords,), where given, replaces :data:`INITIAL_SD`'s first for
    the coordinates themselves."""
    sd = np.repeat([INITIAL_SD[k] * dt_s**k for k in range(order + 1)], n_coords)
    if first_sd is not None:
        sd[:n_coords] = first_sd
    return sd
