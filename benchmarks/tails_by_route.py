"""Check 6a's width error split by the route each fit took (issue 20).

`bayesik validate`'s check 6a fits ``--poses`` poses at sigma = 10 mm with
``--seeds`` seeds each by the default sampler and compares every 95% interval
with the exact posterior's (quadrature: chain1, rotation) or long NUTS's
(chain2, chain3). This prints the same comparison per fit, grouped by the
sampler the pilot sent it to (plain IMH, the extended IMH, NUTS), and per pose
with the seed-to-seed spread and the median Pareto k-hat: where the error
sits, and how many poses and seeds a target of +-0.3% needs (the SE over poses
is printed beside the mean).

Run: ``python benchmarks/tails_by_route.py chain1 [--poses 20] [--seeds 32]``
(chain1: about 1.5 min on one core; chain2/3 add their NUTS references).
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from bayesik.models import MODEL_NAMES
from bayesik.validate import tails


def fits_by_route(name: str, n_poses: int, n_seeds: int, seed: int = 0) -> pd.DataFrame:
    """One row per fit: ``pose``, ``width_error`` (%, mean over the parameters and
    sigma), ``route`` and ``pareto_k``, on check 6a's poses, seeds and reference."""
    fits = tails.tail_fits(name, n_poses, n_seeds, seed)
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
    args = parser.parse_args()
    fits = fits_by_route(args.model, args.poses, args.seeds, args.seed)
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


if __name__ == "__main__":
    main()
