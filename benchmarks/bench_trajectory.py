"""A whole trajectory: per-frame LS, LS + Butterworth, the Kalman smoother, the
trajectory posterior's Laplace fit and its exact draws, in one run.

The trajectory: the paper's 3-link chain moving like a leg in gait (1 Hz
stride, a 2 Hz harmonic), ``--frames`` frames at ``--rate`` Hz, marker noise
``--sigma-mm``, simulated here (the estimators see only the markers).
Printed per method: the median wall time over ``--repeats`` runs after a
first (compiling) one, which is printed apart; the time per frame; the RMSE
against the simulated truth for every coordinate; and for the sampler its
R-hat, bulk and tail ESS over every coordinate and velocity at every frame,
its Pareto k-hat and which sampler drew (IMH, or NUTS where IMH did not mix).

Run: ``python benchmarks/bench_trajectory.py [--frames 1000] [--rate 200] [--draws 500]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bayesik.kinematics import chain_jacobian, chain_markers
from bayesik.ls import fit_chain_ls
from bayesik.models import paper_chain
from bayesik.observation import ChainObservation
from bayesik.trajectory import fit_trajectory
from bayesik.trajectory.baselines import kalman_smoother, lowpass_ls
from bayesik.trajectory.sample import sample_trajectory


def simulate(n_frames: int, rate_hz: float, sigma_m: float, seed: int):
    t = np.arange(n_frames) / rate_hz
    stride = 2 * np.pi * t
    q = np.stack(
        [
            0.05 * np.sin(stride),
            0.02 * np.cos(2 * stride),
            -1.4 + 0.35 * np.sin(stride),
            -0.6 + 0.5 * np.sin(stride + 1.0) + 0.1 * np.sin(2 * stride),
            0.3 + 0.25 * np.cos(stride + 0.5),
        ],
        axis=1,
    )
    model = paper_chain(3)
    rng = np.random.default_rng(seed)
    markers = chain_markers(q, model) + sigma_m * rng.normal(size=(n_frames, model.n_markers, 2))
    return model, q, ChainObservation(model, markers)


def timed(function, repeats: int):
    start = time.perf_counter()
    result = function()
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return result, first, float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--sigma-mm", type=float, default=2.0)
    parser.add_argument("--draws", type=int, default=1000, help="per chain, 4 chains")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model, q_true, obs = simulate(args.frames, args.rate, args.sigma_mm / 1e3, args.seed)
    n = args.frames

    ls, ls_first, ls_time = timed(lambda: fit_chain_ls(obs), args.repeats)
    q_ls = ls.q.copy()
    q_ls[:, 2:] = np.unwrap(q_ls[:, 2:], axis=0)
    low, _, low_time = timed(
        lambda: lowpass_ls(q_ls, args.rate, angle_mask=model.angle_mask), args.repeats
    )
    fit, fit_first, fit_time = timed(lambda: fit_trajectory(obs, args.rate), args.repeats)
    kalman, _, kalman_time = timed(
        lambda: kalman_smoother(
            lambda q: chain_jacobian(q, model),
            obs.markers_m,
            args.rate,
            fit.density,
            fit.sigma_m,
            first_q=q_ls[0],
        ),
        args.repeats,
    )
    posterior, sample_first, sample_time = timed(
        lambda: sample_trajectory(fit, seed=args.seed, n_chains=4, n_draws=args.draws),
        args.repeats,
    )

    def rmse(q):
        return np.sqrt(np.nanmean((q - q_true) ** 2, axis=0))

    rows = [
        ("per-frame LS", ls_time, rmse(q_ls)),
        ("LS + Butterworth 6 Hz", ls_time + low_time, rmse(low)),
        ("Kalman/RTS smoother (its hyperparameters)", kalman_time, rmse(kalman.q)),
        ("trajectory Laplace (type-II ML)", fit_time, rmse(fit.q)),
        ("trajectory draws (posterior mean)", sample_time, rmse(posterior.q.mean(axis=(0, 1)))),
    ]
    print(
        f"3-link chain, {n} frames at {args.rate:g} Hz, sigma {args.sigma_mm:g} mm; "
        f"median of {args.repeats} after a first run"
    )
    names = " ".join(f"{name:>8}" for name in model.param_names)
    print(f"{'method':44} {'time s':>8} {'ms/frame':>9}  RMSE (mm, mrad): {names}")
    for name, seconds, error in rows:
        errors = " ".join(f"{1e3 * e:8.3f}" for e in error)
        print(f"{name:44} {seconds:8.3f} {1e3 * seconds / n:9.3f}  {'':17}{errors}")
    print(
        f"first runs (compiling): LS {ls_first:.2f} s, trajectory fit {fit_first:.2f} s, "
        f"draws {sample_first:.2f} s"
    )
    print(
        f"trajectory: order {fit.order}, sigma {1e3 * fit.sigma_m:.3f} mm, "
        f"{fit.laplace.n_newton} Gauss-Newton steps, {fit.laplace.n_outer} rounds"
    )
    print(
        f"draws: {posterior.sampler}, 4 x {args.draws}, ok {posterior.ok}, "
        f"R-hat max {posterior.rhat_max:.4f}, ESS bulk min {posterior.ess_bulk_min:.0f}, "
        f"tail min {posterior.ess_tail_min:.0f}, Pareto k {posterior.pareto_k:.3f}, "
        f"acceptance {np.round(posterior.acceptance, 3).tolist()}"
    )
    if posterior.imh_diagnostics:
        print(f"  IMH first: {posterior.imh_diagnostics}")
    lo, hi = posterior.interval("q")
    covered = np.mean((q_true >= lo) & (q_true <= hi), axis=0)
    print("95% interval coverage over frames (one trajectory):", np.round(covered, 3).tolist())


if __name__ == "__main__":
    main()
