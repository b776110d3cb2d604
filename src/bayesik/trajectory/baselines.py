"""The trajectories users compute today, to compare the trajectory posterior with.

- :func:`lowpass_ls`: per-frame LS, then a zero-lag Butterworth low-pass
  (``scipy.signal.butter`` + ``filtfilt``; 4th order, 6 Hz by default, as for
  walking), each run of fitted frames filtered on its own: a gap is left a gap.
- :func:`kalman_smoother`: the extended Kalman filter and Rauch–Tung–Striebel
  smoother in covariance form (De Groote et al. 2008), linearised at each
  frame's prediction, on the same integrated Wiener process prior as the
  trajectory model. Where the observations are linear it gives that model's
  exact posterior mean and covariance (tested against :mod:`.laplace`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from bayesik.trajectory.prior import initial_sd, scaled_density, transition

BUTTERWORTH_ORDER = 4
BUTTERWORTH_CUTOFF_HZ = 6.0


def _runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` of every run of True in ``valid``."""
    edges = np.diff(np.concatenate([[0], valid.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def lowpass_ls(
    q_ls: np.ndarray,
    rate_hz: float,
    cutoff_hz: float = BUTTERWORTH_CUTOFF_HZ,
    order: int = BUTTERWORTH_ORDER,
    angle_mask=None,
) -> np.ndarray:
    """Per-frame poses low-passed by a zero-lag Butterworth filter.

    Parameters
    ----------
    q_ls : ndarray, shape (T, d)
        Per-frame LS poses; NaN rows for frames not fitted.
    rate_hz, cutoff_hz : float
    order : int
        Of the filter; ``filtfilt`` runs it forward and back, so the response
        is of twice this order and has no lag.
    angle_mask : ndarray of bool, shape (d,), optional
        Angle columns, unwrapped (within each run) before filtering.

    Returns
    -------
    ndarray, shape (T, d)
        NaN where ``q_ls`` is, and in runs too short to filter (at most
        ``3 * (2 order + 1)`` frames, ``filtfilt``'s padding).

    Examples
    --------
    >>> t = np.arange(200) / 100.0
    >>> noise = 0.01 * np.random.default_rng(0).normal(size=(200, 1))
    >>> noisy = np.sin(2 * np.pi * t)[:, None] + noise
    >>> smooth = lowpass_ls(noisy, 100.0)
    >>> bool(np.abs(smooth - np.sin(2 * np.pi * t)[:, None])[20:-20].max() < 0.01)
    True
    """
    q_ls = np.asarray(q_ls, dtype=float)
    if not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"cutoff_hz must be in (0, {rate_hz / 2}) Hz (Nyquist), got {cutoff_hz}")
    b, a = signal.butter(order, cutoff_hz / (rate_hz / 2))
    out = np.full_like(q_ls, np.nan)
    pad = 3 * max(len(a), len(b))
    for start, stop in _runs(np.all(np.isfinite(q_ls), axis=1)):
        if stop - start <= pad:
            continue
        run = q_ls[start:stop].copy()
        if angle_mask is not None:
            run[:, angle_mask] = np.unwrap(run[:, angle_mask], axis=0)
        out[start:stop] = signal.filtfilt(b, a, run, axis=0)
    return out


@dataclass(frozen=True, eq=False)
class KalmanResult:
    """Smoothed states of :func:`kalman_smoother`.

    Attributes
    ----------
    state : ndarray, shape (T, D)
        Smoothed means of the scaled state ``(q, dt q', ...)``.
    covariance : ndarray, shape (T, D, D)
    q, q_sd, velocity, velocity_sd : ndarray, shape (T, d)
        In m, rad, per s.
    """

    state: np.ndarray
    covariance: np.ndarray
    q: np.ndarray
    q_sd: np.ndarray
    velocity: np.ndarray
    velocity_sd: np.ndarray


def kalman_smoother(
    observe_and_jacobian,
    markers: np.ndarray,
    rate_hz: float,
    density: np.ndarray,
    sigma_m,
    first_q: np.ndarray,
    order: int = 1,
) -> KalmanResult:
    """Extended Kalman filter and RTS smoother (covariance form).

    Parameters
    ----------
    observe_and_jacobian : callable
        ``q`` (d,) -> predicted markers (m, k) and their Jacobian (m, k, d).
    markers : ndarray, shape (T, m, k)
        NaN where missing.
    rate_hz : float
    density : ndarray, shape (d,)
        Spectral density of each coordinate (as :class:`~.fit.TrajectoryFit`'s).
    sigma_m : float or ndarray, shape (T,)
        The marker noise sd, one or per frame.
    first_q : ndarray, shape (d,)
        Prior mean of the first frame's pose (the first frame's LS pose, as
        users start it), with the vague sd of :data:`~.prior.INITIAL_SD`; the
        filter linearises the first frame there (at zero it can settle on
        another branch).
    order : int
    """
    dt_s = 1.0 / rate_hz
    markers = np.asarray(markers, dtype=float)
    n_frames = markers.shape[0]
    sigma_t = np.broadcast_to(np.asarray(sigma_m, dtype=float), (n_frames,))
    d = len(density)
    a1, q1 = transition(order)
    a = np.kron(a1, np.eye(d))
    process = np.kron(q1, np.diag(scaled_density(np.asarray(density), order, dt_s)))
    size = a.shape[0]
    mean = np.zeros(size)
    mean[:d] = first_q
    cov = np.diag(initial_sd(order, dt_s, d) ** 2)
    filtered_mean = np.empty((n_frames, size))
    filtered_cov = np.empty((n_frames, size, size))
    predicted_mean = np.empty_like(filtered_mean)
    predicted_cov = np.empty_like(filtered_cov)
    for t in range(n_frames):
        if t > 0:
            mean, cov = a @ mean, a @ cov @ a.T + process
        predicted_mean[t], predicted_cov[t] = mean, cov
        seen = np.all(np.isfinite(markers[t]), axis=-1)
        if seen.any():
            predicted, jacobian = observe_and_jacobian(mean[:d])
            h = np.zeros((int(seen.sum()) * markers.shape[-1], size))
            h[:, :d] = jacobian[seen].reshape(-1, d)
            innovation = (markers[t][seen] - predicted[seen]).ravel()
            variance = sigma_t[t] ** 2
            gain_t = np.linalg.solve(h @ cov @ h.T + variance * np.eye(len(h)), h @ cov).T
            mean = mean + gain_t @ innovation
            joseph = np.eye(size) - gain_t @ h
            cov = joseph @ cov @ joseph.T + variance * gain_t @ gain_t.T
        filtered_mean[t], filtered_cov[t] = mean, cov
    smoothed_mean, smoothed_cov = filtered_mean.copy(), filtered_cov.copy()
    for t in range(n_frames - 2, -1, -1):
        gain = np.linalg.solve(predicted_cov[t + 1], a @ filtered_cov[t]).T
        smoothed_mean[t] = filtered_mean[t] + gain @ (smoothed_mean[t + 1] - predicted_mean[t + 1])
        smoothed_cov[t] = (
            filtered_cov[t] + gain @ (smoothed_cov[t + 1] - predicted_cov[t + 1]) @ gain.T
        )
    sd = np.sqrt(np.diagonal(smoothed_cov, axis1=-2, axis2=-1))
    return KalmanResult(
        state=smoothed_mean,
        covariance=smoothed_cov,
        q=smoothed_mean[:, :d],
        q_sd=sd[:, :d],
        velocity=smoothed_mean[:, d : 2 * d] / dt_s,
        velocity_sd=sd[:, d : 2 * d] / dt_s,
    )
