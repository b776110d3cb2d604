"""Check 7: the default sampler's tails at high noise, against exact references.

At sigma = 10 mm a pose's posterior is far from Gaussian (Student-t-like, with
a heavy tail in sigma), which is where an independence sampler's proposal can
be too light without its R-hat seeing it. On ``n_poses`` poses, each fitted
with ``n_seeds`` independent seeds, every quantile of the default sampler is
compared with a reference: the exact posterior by quadrature for chain1 and
the rotation (:mod:`bayesik.validate.quadrature`), a long NUTS run for chain2
and chain3 (:data:`REFERENCE_CHAINS` chains of 1000 draws).

Per model and quantile, in the reference's scale: its 95% width / 3.92 (its
sd where it is normal; the rotation's CoR, flat on the translation, has tails
out to its box that make the sd itself meaningless where the turn is not
resolved from zero):

- ``bias``: the mean over poses and seeds of (sampler - reference) / scale, with
  its standard error over seeds (a long-NUTS reference's own error added);
- ``width_error``: the 95% interval's width over the reference's, minus 1;
- ``mcse_ratio``: the median over poses and parameters of the reported MCSE
  (:func:`bayesik.validate.reference.quantile_mcse`, RMS over seeds) over the
  measured spread across seeds (1 is honest).

:func:`stress_coverage` gives the coverage of the 95% intervals in the
rotation's stress design, for the sampler and for the exact posterior under
the same prior: where the two agree, what coverage is lost is the prior's.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy import special

from bayesik import ls
from bayesik.bayes import fit_posterior
from bayesik.bayes.priors import Vague
from bayesik.kinematics import branch_shift
from bayesik.models import MODEL_NAMES, RotationModel, model_by_name
from bayesik.simulate import DESIGNS, simulate
from bayesik.units import DEG, MM
from bayesik.validate.quadrature import exact_marginals
from bayesik.validate.reference import QUANTILES, summaries
from bayesik.validate.stats import check_seed

HIGH_NOISE_M = 10 * MM
REFERENCE_CHAINS = 32
"""Chains of 1000 draws of the long NUTS reference of chain2 and chain3."""
WIDTH_TOLERANCE = 0.003
BIAS_TOLERANCE_SD = 0.02
MCSE_TOLERANCE = 0.15
STRESS_AGREEMENT = 0.95
"""The issue's targets: the 95% width within 0.3%, every quantile's mean bias
within 0.02 of the reference's scale (its 95% width / 3.92, the sd where
normal), the reported MCSE within 15% of the measured spread; in the stress
design, sampler and exact posterior agree on >= 95% of poses."""
EXACT_MODELS = ("chain1", "rotation")
HIGH_NOISE = dataclasses.replace(
    DESIGNS["code-2021"], name="high-noise", sigma_range_m=(HIGH_NOISE_M, HIGH_NOISE_M)
)
"""The code-2021 design with the marker noise sd fixed at 10 mm."""
STRESS = dataclasses.replace(
    HIGH_NOISE, name="stress", dphi_range_rad=(5 * DEG, 5 * DEG), cor_true_m=(0.3, -0.2)
)
"""The rotation's stress design: a 5 deg turn about a CoR at (0.3, -0.2) m,
far from the segment, at 10 mm noise."""


def _reference(model_name, obs, seed, chains=REFERENCE_CHAINS):
    """``(quantiles (n, len(QUANTILES), p + 1), mcse or None, centre (n, p))``."""
    model = obs.model
    if model_name in EXACT_MODELS:
        laplace = ls.estimate("ls", obs)
        prior = Vague().arrays(model.angle_mask, laplace, laplace)
        exact = exact_marginals(obs, prior, QUANTILES)
        quantiles = np.stack([e.quantiles for e in exact])
        return quantiles, None, laplace.q
    nuts = fit_posterior(obs, sampler="nuts", n_chains=chains, seed=seed)
    stats = summaries(nuts.draws, nuts.sigma_draws)
    quantiles = np.stack([stats[f"q{p}"][0] for p in QUANTILES], axis=1)
    mcse = np.stack([stats[f"q{p}"][1] for p in QUANTILES], axis=1)
    return quantiles, mcse, nuts.mean


class TailFits(NamedTuple):
    """Check 6a's fits: the reference's ``quantiles`` (n, Q, p + 1) and their MCSE
    (None where exact), and each fit's (pose ``i`` with seed ``s`` is row
    ``s * n + i``) ``quantiles`` and ``mcse`` (n * S, Q, p + 1) of its
    ``posterior``, its angles on the reference's branch."""

    reference: np.ndarray
    reference_mcse: np.ndarray | None
    quantiles: np.ndarray
    mcse: np.ndarray
    posterior: object


def tail_fits(
    model_name: str,
    n_poses: int = 20,
    n_seeds: int = 32,
    seed: int = 0,
    sampler: str = "default",
    reference_chains: int = REFERENCE_CHAINS,
) -> TailFits:
    """Fit check 6a's ``n_poses`` poses at 10 mm noise ``n_seeds`` times each (one
    batch) and compute their reference (see :func:`tail_table`)."""
    model = model_by_name(model_name)
    index = MODEL_NAMES.index(model_name)
    _, obs = simulate(model, HIGH_NOISE, n_poses, seed=check_seed(seed, "tails", index))
    ref_q, ref_mcse, ref_centre = _reference(
        model_name, obs, check_seed(seed, "tails", index, 1), reference_chains
    )
    pose = np.tile(np.arange(n_poses), n_seeds)
    posterior = fit_posterior(
        obs.subset(pose),
        sampler=sampler,
        seed=check_seed(seed, "tails", index, 2),
        pose_ids=np.arange(n_poses * n_seeds),
    )
    shift = np.where(model.angle_mask, branch_shift(posterior.mean, ref_centre[pose]), 0.0)
    stats = summaries(posterior.draws + shift[:, None, None, :], posterior.sigma_draws)
    value = np.stack([stats[f"q{p}"][0] for p in QUANTILES], axis=1)
    mcse = np.stack([stats[f"q{p}"][1] for p in QUANTILES], axis=1)
    return TailFits(ref_q, ref_mcse, value, mcse, posterior)


def tail_table(
    model_name: str,
    n_poses: int = 20,
    n_seeds: int = 32,
    seed: int = 0,
    sampler: str = "default",
    reference_chains: int = REFERENCE_CHAINS,
):
    """The default sampler's quantiles against the reference at 10 mm noise: the
    :func:`tail_cells` of :func:`tail_fits`.

    Returns
    -------
    cells : DataFrame
        One row per (pose, param, quantile): ``bias`` and its ``bias_se`` (sd
        units, over seeds), ``mcse_reported`` (RMS over seeds) and
        ``spread`` (sd over seeds), both in the parameter's units.
    routing : dict
        Fractions of the fits drawn by the extended IMH and by NUTS.
    """
    fits = tail_fits(model_name, n_poses, n_seeds, seed, sampler, reference_chains)
    return tail_cells(model_name, fits)


def tail_cells(model_name: str, fits: TailFits):
    """:func:`tail_table` of ``model_name``'s check 6a ``fits`` (from :func:`tail_fits`)."""
    model = model_by_name(model_name)
    n_poses = fits.reference.shape[0]
    n_seeds = fits.quantiles.shape[0] // n_poses
    ref_q, ref_mcse, posterior = fits.reference, fits.reference_mcse, fits.posterior
    value = fits.quantiles.reshape(n_seeds, n_poses, *fits.quantiles.shape[1:])
    mcse = fits.mcse.reshape(n_seeds, n_poses, *fits.mcse.shape[1:])
    # the scale: the reference's 95% width / 3.92 (QUANTILES run from 2.5% to 97.5%)
    ref_sd = (ref_q[:, -1] - ref_q[:, 0]) / (2 * special.ndtri(0.975))
    scaled = (value - ref_q) / ref_sd[:, None, :]
    bias = scaled.mean(axis=0)
    bias_var = scaled.var(axis=0, ddof=1) / n_seeds
    if ref_mcse is not None:
        bias_var = bias_var + (ref_mcse / ref_sd[:, None, :]) ** 2
    names = model.param_names + ("sigma",)
    rows = []
    for i in range(n_poses):
        for k, p in enumerate(QUANTILES):
            for j, name in enumerate(names):
                rows.append(
                    {
                        "model": model_name,
                        "pose": i,
                        "param": name,
                        "quantile": p,
                        "bias": bias[i, k, j],
                        "bias_se": np.sqrt(bias_var[i, k, j]),
                        "mcse_reported": np.sqrt(np.mean(mcse[:, i, k, j] ** 2)),
                        "spread": value[:, i, k, j].std(ddof=1),
                        "width": np.mean(value[:, i, -1, j] - value[:, i, 0, j]),
                        "width_reference": ref_q[i, -1, j] - ref_q[i, 0, j],
                    }
                )
    routing = {
        "extended": float(np.mean(posterior.sample_stats["extended"])),
        "nuts": float(np.mean(posterior.sample_stats["fallback"])),
    }
    return pd.DataFrame(rows), routing


def tail_summary(cells: pd.DataFrame) -> pd.DataFrame:
    """Per (model, quantile): mean ``bias`` (sd units) with its SE, the largest
    pose's |bias| z, the median ``mcse_ratio``, and (one value per model) the
    mean 95% ``width_error`` with its SE over poses and parameters."""

    def one(rows):
        n = len(rows)
        bias = rows["bias"].mean()
        return pd.Series(
            {
                "bias_sd": bias,
                "bias_se": np.sqrt(np.sum(rows["bias_se"] ** 2)) / n,
                "max_abs_z": float(np.max(np.abs(rows["bias"] / rows["bias_se"]))),
                "mcse_ratio": float(np.median(rows["mcse_reported"] / rows["spread"])),
            }
        )

    out = cells.groupby(["model", "quantile"], sort=False).apply(one, include_groups=False)
    width = cells[cells["quantile"] == QUANTILES[0]]
    error = width["width"] / width["width_reference"] - 1
    per_model = error.groupby(width["model"]).agg(["mean", "sem"])
    out = out.reset_index()
    out["width_error"] = out["model"].map(per_model["mean"])
    out["width_error_se"] = out["model"].map(per_model["sem"])
    return out


def coverage_floor(n_poses: int, nominal: float = 0.95) -> float:
    """The least coverage of ``nominal`` intervals over ``n_poses`` that is within 3
    binomial SE of ``nominal``."""
    return nominal - 3 * np.sqrt(nominal * (1 - nominal) / n_poses)


def stress_coverage(n_poses: int = 200, seed: int = 0) -> pd.DataFrame:
    """Coverage of the 95% intervals in :data:`STRESS`: the default sampler's and
    the exact posterior's under the same (vague) prior, one row per parameter.

    The vague prior is flat on the rotation's translation; a box flat on the CoR
    (``Vague(rotation_measure="cor")``) covers the turn far less here (see
    :class:`~bayesik.bayes.priors.Vague`)."""
    model = RotationModel()
    truth, obs = simulate(model, STRESS, n_poses, seed=check_seed(seed, "tails", 9))
    laplace = ls.estimate("ls", obs)
    prior = Vague().arrays(model.angle_mask, laplace, laplace)
    exact = exact_marginals(obs, prior, (0.025, 0.975))
    posterior = fit_posterior(obs, seed=check_seed(seed, "tails", 9, 1))
    low, high = posterior.interval(0.95)
    s_low, s_high = posterior.sigma_interval(0.95)
    low, high = np.column_stack([low, s_low]), np.column_stack([high, s_high])
    exact_q = np.stack([e.quantiles for e in exact])  # (n, 2, p + 1)
    q_true = np.column_stack([truth.q, truth.sigma_m])
    shift = np.zeros_like(q_true)
    shift[:, 2] = branch_shift(q_true[:, 2], laplace.q[:, 2])
    q_true = q_true + shift
    sampler_in = (low <= q_true) & (q_true <= high)
    exact_in = (exact_q[:, 0] <= q_true) & (q_true <= exact_q[:, 1])
    return pd.DataFrame(
        {
            "param": model.param_names + ("sigma",),
            "coverage_sampler": sampler_in.mean(axis=0),
            "coverage_exact": exact_in.mean(axis=0),
            "verdicts_agree": (sampler_in == exact_in).mean(axis=0),
            "poses": n_poses,
            "converged": posterior.converged().mean(),
            "nuts": np.mean(posterior.sample_stats["fallback"]),
        }
    )
