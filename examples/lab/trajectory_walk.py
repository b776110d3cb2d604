"""A real walk as one trajectory: OpenSim's subject01, its shank hidden for a while.

The data are those of ``compare_with_opensim.py`` (tests/data/opensim-core,
Apache-2.0, see its README): the right leg as a sagittal thigh-shank-foot
chain calibrated from the static trial, and the walk (151 frames, 60 Hz).
This script:

1. fits the walk frame by frame (LS) and as one trajectory
   (:func:`bayesik.trajectory.fit_trajectory`, then exact draws), first with
   every marker and then with the shank's three markers blanked over
   :data:`GAP` (0.5 s, a fifth of the walk), as an occlusion would;
2. prints the learned noise sd and smoothness, the draws' diagnostics, and how
   far the gap's estimates are from the full data's, in the gap's own sd;
3. draws ``trajectory_walk.png``: the knee angle (shank minus thigh) and the
   shank's angular velocity, with 95% bands, both fits, the gap shaded.

Run: ``python examples/lab/trajectory_walk.py [--out DIR]`` (default
``examples/lab/out``; the figure is also copied beside this script).
"""

from __future__ import annotations

import shutil

import numpy as np
from matplotlib.figure import Figure
from walk import HERE, load_walk

from bayesik.ls import fit_chain_ls
from bayesik.observation import ChainObservation
from bayesik.trajectory import fit_trajectory
from bayesik.trajectory.sample import sample_trajectory

GAP = slice(70, 100)
"""Frames whose shank markers are blanked (0.5 s at 60 Hz)."""


def fit_both(obs: ChainObservation, rate_hz: float, seed: int):
    fit = fit_trajectory(obs, rate_hz)
    return fit, sample_trajectory(fit, seed=seed, n_chains=4, n_draws=1000)


def knee(q: np.ndarray) -> np.ndarray:
    """The knee angle: the shank's angle relative to the thigh (phi2), in degrees."""
    return np.degrees(q[..., 3])


def main() -> None:
    out, recording, full = load_walk(__doc__.splitlines()[0])
    rate = recording.data.rate_hz
    time = np.arange(recording.n_frames) / rate
    model = full.model
    shank = np.asarray(model.marker_segment) == 1
    hidden = np.array(full.markers_m)
    hidden[GAP, shank] = np.nan
    gapped = ChainObservation(model, hidden)

    q_ls = fit_chain_ls(full).q
    q_ls[:, 2:] = np.unwrap(q_ls[:, 2:], axis=0)
    fit_full, draws_full = fit_both(full, rate, seed=0)
    fit_gap, draws_gap = fit_both(gapped, rate, seed=0)

    for name, fit, draws in (
        ("all markers", fit_full, draws_full),
        ("shank hidden", fit_gap, draws_gap),
    ):
        print(
            f"{name}: sigma {1e3 * fit.sigma_m:.2f} mm (per-frame LS median "
            f"{1e3 * np.median(fit_chain_ls(full).sigma_hat_m):.2f} mm), order {fit.order}, "
            f"fit {fit.duration_s:.1f} s; draws {draws.sampler} ok={draws.ok} "
            f"R-hat {draws.rhat_max:.4f} ESS bulk/tail {draws.ess_bulk_min:.0f}/"
            f"{draws.ess_tail_min:.0f} k-hat {draws.pareto_k:.2f}, {draws.duration_s:.1f} s"
        )
    sd_gap = fit_gap.q_sd[GAP, 3]
    sd_seen = np.median(fit_full.q_sd[:, 3])
    moved = np.abs(fit_gap.q[GAP, 3] - fit_full.q[GAP, 3]) / sd_gap
    print(
        f"knee in the gap: sd {np.degrees(sd_gap).min():.2f}-{np.degrees(sd_gap).max():.2f} deg "
        f"(with its markers {np.degrees(sd_seen):.2f} deg); gap estimate from the full data's: "
        f"at most {moved.max():.2f} of the gap's sd"
    )
    print(
        f"knee, per-frame LS against the full-data trajectory: RMS "
        f"{np.degrees(np.sqrt(np.mean((q_ls[:, 3] - fit_full.q[:, 3]) ** 2))):.2f} deg"
    )

    figure = Figure(figsize=(8, 6.5))
    top, bottom = figure.subplots(2, 1, sharex=True)
    for ax in (top, bottom):
        ax.axvspan(time[GAP.start], time[GAP.stop - 1], color="0.9", label="shank markers hidden")
    lo, hi = draws_gap.interval("q")
    top.fill_between(
        time, knee(lo), knee(hi), color="C0", alpha=0.3, label="trajectory, shank hidden: 95%"
    )
    top.plot(time, knee(draws_gap.q.mean(axis=(0, 1))), color="C0", lw=1.2)
    top.plot(time, knee(fit_full.q), color="k", lw=0.8, ls="--", label="trajectory, all markers")
    top.plot(time, knee(q_ls), ".", color="C3", ms=2.5, label="per-frame LS, all markers")
    top.set_ylabel("knee angle, phi2 (deg)")
    top.legend(fontsize=7, loc="best")
    lo, hi = draws_gap.interval("velocity")
    bottom.fill_between(time, np.degrees(lo[:, 3]), np.degrees(hi[:, 3]), color="C0", alpha=0.3)
    bottom.plot(time, np.degrees(draws_gap.velocity.mean(axis=(0, 1))[:, 3]), color="C0", lw=1.2)
    bottom.plot(time, np.degrees(fit_full.velocity[:, 3]), color="k", lw=0.8, ls="--")
    bottom.plot(time, np.degrees(np.gradient(q_ls[:, 3], 1 / rate)), ".", color="C3", ms=2.5)
    bottom.set_ylabel("knee angular velocity (deg/s)")
    bottom.set_xlabel("time from the first frame (s)")
    figure.suptitle("OpenSim subject01 walk, right knee: one trajectory posterior", fontsize=10)
    figure.tight_layout()
    figure.savefig(out / "trajectory_walk.png", dpi=130)
    shutil.copy(out / "trajectory_walk.png", HERE / "trajectory_walk.png")
    print(f"wrote {out / 'trajectory_walk.png'}")


if __name__ == "__main__":
    main()
