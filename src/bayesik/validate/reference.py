"""Check 3: the default sampler agrees with a long run of the reference sampler (NUTS).

On the same poses, the default sampler's posterior summaries are compared with
a NUTS run four times as long (16 chains of 1000 draws after 1000 warm-up
steps): each summary's difference over its Monte Carlo standard error,
``z = (default - reference) / sqrt(mcse_default^2 + mcse_reference^2)``, is
approximately standard normal when both are right. Standard errors come from
ArviZ (``mcse`` of the mean and of quantiles, from bulk and tail ESS).

Compared: the posterior mean, and the 2.5, 25, 50, 75 and 97.5% quantiles of
every parameter and sigma. A standard deviation is reported but not judged:
with 4 markers a chain1 or rotation posterior is close to a Student-t with 5
degrees of freedom, whose sample sd has a heavy-tailed error (its fourth
moment barely exists), so its ESS-based standard error is not trustworthy.
Quantiles carry the same information about spread and keep honest errors.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from bayesik.bayes import fit_posterior
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.simulate import simulate
from bayesik.validate.stats import check_seed

QUANTILES = (0.025, 0.25, 0.5, 0.75, 0.975)
REFERENCE_CHAINS = 16
"""Chains of the long NUTS run (each 1000 warm-up + 1000 draws)."""


def _dataset(draws: np.ndarray, sigma_draws: np.ndarray):
    """Pose and sigma draws as one ArviZ dataset with dims (chain, draw, pose, param)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        import arviz as az

    draws = np.concatenate([draws, sigma_draws[..., None]], axis=-1)
    return az, az.convert_to_dataset(np.moveaxis(draws, (1, 2), (0, 1)))


def summaries(draws: np.ndarray, sigma_draws: np.ndarray) -> dict:
    """Each summary and its Monte Carlo standard error, arrays of shape (n, p + 1).

    ``draws`` (n, chains, draws, p) and ``sigma_draws`` (n, chains, draws) as in
    :class:`~bayesik.bayes.Posterior`.

    Keys: ``mean``, ``q0.025`` ... ``q0.975`` and ``sd``.
    """
    az, data = _dataset(draws, sigma_draws)
    values = data["x"].values
    flat = values.reshape(-1, *values.shape[2:])
    out = {"mean": (flat.mean(axis=0), az.mcse(data, method="mean")["x"].values)}
    for p in QUANTILES:
        out[f"q{p}"] = (
            np.quantile(flat, p, axis=0),
            az.mcse(data, method="quantile", prob=p)["x"].values,
        )
    out["sd"] = (flat.std(axis=0, ddof=1), az.mcse(data, method="sd")["x"].values)
    return out


def compare_samplers(
    model_name: str,
    n_poses: int = 20,
    seed: int = 0,
    sampler: str = "default",
    reference_chains: int = REFERENCE_CHAINS,
) -> pd.DataFrame:
    """The default sampler against long NUTS runs on ``n_poses`` poses of the code-2021 design.

    Returns
    -------
    DataFrame
        One row per (pose, param, stat): ``model, pose, param, stat, sampler,
        value, reference, mcse, mcse_reference, z, judged`` (False for
        ``sd``), ``converged`` and ``reference_converged`` (the pose's own
        diagnostics, R-hat and ESS, passed).
    """
    model = model_by_name(model_name)
    index = MODEL_NAMES.index(model_name)
    truth, obs = simulate(
        model, "code-2021", n_poses, seed=check_seed(seed, "reference", index), stream=0
    )
    ours = fit_posterior(obs, sampler=sampler, seed=check_seed(seed, "reference", index, 1))
    reference = fit_posterior(
        obs,
        sampler="nuts",
        n_chains=reference_chains,
        seed=check_seed(seed, "reference", index, 2),
    )
    # put the reference's angle draws on our branch (both are contiguous)
    gap = ours.draws.mean(axis=(1, 2)) - reference.draws.mean(axis=(1, 2))
    shift = np.where(model.angle_mask, 2 * np.pi * np.round(gap / (2 * np.pi)), 0.0)
    ours_stats = summaries(ours.draws, ours.sigma_draws)
    reference_stats = summaries(reference.draws + shift[:, None, None, :], reference.sigma_draws)
    names = model.param_names + ("sigma",)
    rows = []
    ours_ok, reference_ok = ours.converged(), reference.converged()
    for stat, (value, mcse) in ours_stats.items():
        ref_value, ref_mcse = reference_stats[stat]
        z = (value - ref_value) / np.sqrt(mcse**2 + ref_mcse**2)
        for i in range(n_poses):
            for j, name in enumerate(names):
                rows.append(
                    {
                        "model": model_name,
                        "pose": i,
                        "param": name,
                        "stat": stat,
                        "sampler": ours.sampler,
                        "value": value[i, j],
                        "reference": ref_value[i, j],
                        "mcse": mcse[i, j],
                        "mcse_reference": ref_mcse[i, j],
                        "z": z[i, j],
                        "judged": stat != "sd",
                        "converged": bool(ours_ok[i]),
                        "reference_converged": bool(reference_ok[i]),
                        "fallback": bool(ours.sample_stats["fallback"][i]),
                    }
                )
    return pd.DataFrame(rows)


def agreement_summary(table: pd.DataFrame, z_max: float) -> pd.DataFrame:
    """Per (model, stat): ``n`` comparisons, ``max_abs_z``, ``rms_z``, ``n_over`` (|z| > z_max)."""
    grouped = table.groupby(["model", "stat"], sort=False)["z"]
    return (
        grouped.agg(
            n="size",
            max_abs_z=lambda z: float(np.max(np.abs(z))),
            rms_z=lambda z: float(np.sqrt(np.mean(z**2))),
            n_over=lambda z: int(np.sum(np.abs(z) > z_max)),
        )
        .reset_index()
        .assign(z_max=z_max)
    )


def plot_z(table: pd.DataFrame, z_max: float, ax=None):
    """The z-scores of one model's comparisons per summary, with the ±z_max limits.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`compare_samplers` for one model.
    """
    from bayesik.validate.plotting import MODEL_LABEL, axes

    ax = axes(ax)
    stats = list(dict.fromkeys(table["stat"]))
    rng = np.random.default_rng(0)  # horizontal jitter only
    for k, stat in enumerate(stats):
        z = table.loc[table["stat"] == stat, "z"].to_numpy()
        color = "#1f77b4" if stat != "sd" else "0.6"
        ax.plot(k + rng.uniform(-0.25, 0.25, len(z)), z, ".", ms=2, color=color)
    ax.axhline(z_max, color="#d62728", lw=0.8, ls="--")
    ax.axhline(-z_max, color="#d62728", lw=0.8, ls="--")
    ax.axhline(0, color="0.4", lw=0.6)
    ax.set_xticks(range(len(stats)), [s.replace("q0.", "q.") for s in stats], fontsize=7)
    ax.set_ylabel("z (default − NUTS) / MCSE", fontsize=8)
    ax.set_title(MODEL_LABEL.get(table["model"].iloc[0], ""), fontsize=9)
    return ax
