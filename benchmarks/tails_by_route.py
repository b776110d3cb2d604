"""Check 6a's width error split by the route each fit took (issue 20).

`bayesik validate`'s check 6a fits ``--poses`` poses at sigma = 10 mm with
``--seeds`` seeds each by the default sampler and compares every 95% interval
with the exact posterior's (quadrature: chain1, rotation) or long NUTS's
(chain2, chain3). This prints check 6a's own summary for the model (every
quantile's bias, the MCSE ratio and the width error, as ``bayesik validate``
computes them), then the same comparison per fit, grouped by the
sampler the pilot sent it to (plain IMH, the extended IMH, NUTS), and per pose
with the seed-to-seed spread and the median Pareto k-hat: where the error
sits, and how many poses and seeds a target of +-0.3% needs (the SE over poses
is printed beside the mean).

Run: ``python benchmarks/tails_by_route.py chain1 [--poses 20] [--seeds 32]``
(chain1: about 1.5 min on one core; chain2/3 add their NUTS references, which
``--reference-cache DIR`` keeps for the next run). ``--q-dof NU`` draws the IMH
proposal's pose component given sigma from a multivariate t of ``NU`` degrees
of freedom (``IMHSettings.q_dof``; the toolkit's is normal), to compare proposals.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from bayesik.bayes import settings
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.validate import tails


def cache_references(folder: Path) -> None:
    """Keep check 6a's references in ``folder``, one file per model, poses and seed:
    a long-NUTS reference (chain2, chain3) is the run's costliest part, and the
    same for every proposal compared."""
    folder.mkdir(parents=True, exist_ok=True)
    compute = tails._reference

    def cached(model_name, obs, seed, chains=tails.REFERENCE_CHAINS):
        path = folder / f"{model_name}-n{obs.n_poses}-s{seed}-c{chains}.npz"
        if path.exists():
            with np.load(path) as saved:
                mcse = saved["mcse"] if saved["mcse"].ndim else None
                return saved["quantiles"], mcse, saved["centre"]
        quantiles, mcse, centre = compute(model_name, obs, seed, chains)
        np.savez(path, quantiles=quantiles, mcse=np.nan if mcse is None else mcse, centre=centre)
        return quantiles, mcse, centre

    tails._reference = cached


def fits_by_route(fits: tails.TailFits, n_poses: int, n_seeds: int) -> pd.DataFrame:
    """One row per fit of check 6a's ``fits``: ``pose``, ``width_error`` (%, mean over
    the parameters and sigma), ``route`` and ``pareto_k``."""
    pose = np.tile(np.arange(n_poses), n_seeds)
    width = fits.quantiles[:, -1] - fits.quantiles[:, 0]
    error = width / (fits.reference[pose, -1] - fits.reference[pose, 0]) - 1

    def per_fit(stat):
        return np.asarray(fits.posterior.sample_stats[stat]).reshape(pose.size, -1)

    nuts, extended = per_fit("fallback").any(axis=1), per_fit("extended").any(axis=1)
    return pd.DataFrame(
        {
            "pose": pose,
            "width_error": 100 * error.mean(axis=1),
            "route": np.where(nuts, "nuts", np.where(extended, "imh-extended", "imh")),
            "pareto_k": per_fit("pareto_k").mean(axis=1),
        }
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", choices=MODEL_NAMES)
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reference-cache", type=Path, help="a folder to keep the references in")
    parser.add_argument(
        "--q-dof",
        type=float,
        default=settings.POSE_DOF,
        help="the IMH proposal's pose dof given sigma (0: normal; default: the toolkit's)",
    )
    args = parser.parse_args()
    settings.POSE_DOF = args.q_dof
    if args.reference_cache is not None:
        cache_references(args.reference_cache)
    tail_fits = tails.tail_fits(args.model, args.poses, args.seeds, args.seed)
    cells, _ = tails.tail_cells(args.model, tail_fits)
    print("check 6a's summary (bayesik validate):")
    print(tails.tail_summary(cells).round(4).to_string(index=False))
    fits = fits_by_route(tail_fits, args.poses, args.seeds)
    per_pose = fits.groupby("pose")["width_error"].mean()
    print(
        f"{args.model}: 95% width error {per_pose.mean():+.3f}% "
        f"(SE over poses {per_pose.sem():.3f}), {args.poses} poses x {args.seeds} seeds"
    )
    print("\nby route (% of the reference's width):")
    routes = fits.groupby("route")["width_error"].agg(["count", "mean", "sem", "median"])
    print(routes.round(3).to_string())
    print("\nby pose:")
    poses = fits.groupby("pose").agg(
        width_error=("width_error", "mean"),
        seed_sd=("width_error", "std"),
        nuts=("route", lambda r: float(np.mean(r == "nuts"))),
        extended=("route", lambda r: float(np.mean(r == "imh-extended"))),
        pareto_k=("pareto_k", "median"),
    )
    print(poses.round(3).to_string())
    print(
        f"\nmedians over poses: seed-to-seed sd {poses['seed_sd'].median():.2f}%, "
        f"Pareto k-hat {poses['pareto_k'].median():.3f}; "
        f"fits to NUTS {np.mean(fits['route'] == 'nuts'):.1%}, "
        f"to the extended IMH {np.mean(fits['route'] == 'imh-extended'):.1%}"
    )
    pose = np.tile(np.arange(args.poses), args.seeds)
    width = tail_fits.quantiles[:, -1] - tail_fits.quantiles[:, 0]
    error = 100 * (width / (tail_fits.reference[pose, -1] - tail_fits.reference[pose, 0]) - 1)
    spread = np.median(error.reshape(args.seeds, args.poses, -1).std(axis=0, ddof=1), axis=0)
    names = model_by_name(args.model).param_names + ("sigma",)
    print(
        "seed-to-seed sd of each parameter's width error, median over poses (%): "
        + ", ".join(f"{name} {value:.2f}" for name, value in zip(names, spread, strict=True))
        + " (independent draws: benchmarks/width_floor.py)"
    )


if __name__ == "__main__":
    main()
