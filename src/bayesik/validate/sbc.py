"""Check 2b: simulation-based calibration (Talts et al. 2018) of B-IK.

If truths ``(q, sigma)`` are drawn from the prior, markers from the likelihood
given them, and the posterior is fitted under that *same* prior, then the rank
of each true value among ``L`` independent posterior draws is uniform on
``0..L``, for every parameter, whatever the data, when (and only when, for
ranks) the likelihood, the prior and the sampler are all right. The vague
prior is centred on the data's LS estimate, so it cannot be drawn from before
the data exist; the check uses a proper :class:`~bayesik.bayes.Custom` prior
that mixes the three families (normal, Student-t, uniform) at widths like the
likelihood's, so the prior visibly shapes the posterior, and sigma
log-uniform over the code-2021 range.

The rotation's likelihood takes the first frame as given (DESIGN.md), with
residual sd ``sqrt(2) sigma`` (both frames are noisy; sigma is the marker
noise); its data here follow it exactly: ``after = r + R(dphi) (before - r) +
sqrt(2) sigma e``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from bayesik.bayes import Custom, Normal, StudentT, Uniform, fit_posterior
from bayesik.kinematics import chain_markers, nearest_branch, rotate_about, rotation_matrix
from bayesik.models import MODEL_NAMES, marker_noise_scale, model_by_name
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.units import DEG
from bayesik.validate.stats import binomial_bounds, check_rng, check_seed

SIGMA_RANGE_M = (0.2e-3, 2.0e-3)
"""sigma is log-uniform over this range (m) in the SBC prior."""

N_RANK_DRAWS = 99
"""Posterior draws each truth is ranked among (ranks 0..99), thinned from all chains."""

N_BINS = 20
"""Rank histogram bins (5 ranks each)."""

_CHAIN_FAMILIES = {
    # a few times wider than the likelihood at sigma = 1 mm (LS sd: r 1.2-2.6 mm,
    # angles 5-9 mrad), so the prior shapes the posterior of a noisy pose
    "rx": Normal(0.0, 5e-3),
    "ry": StudentT(0.0, 5e-3, 4.0),
    "phi1": Normal(30 * DEG, 0.03),
    "phi2": StudentT(-40 * DEG, 0.03, 5.0),
    "phi3": Normal(50 * DEG, 0.03),
}
_ROTATION_FAMILIES = {
    "rx": Normal(0.0, 5e-3),
    "ry": StudentT(0.0, 5e-3, 4.0),
    "dphi": Normal(45 * DEG, 0.03),
}


def sbc_prior(model_name: str) -> Custom:
    """The proper prior SBC draws truths from and fits under, for ``model_name``.

    Examples
    --------
    >>> sorted(sbc_prior("chain1").params)
    ['phi1', 'rx', 'ry']
    """
    model = model_by_name(model_name)
    families = _ROTATION_FAMILIES if model.kind == "rotation" else _CHAIN_FAMILIES
    params = {name: families[name] for name in model.param_names}
    return Custom(params, sigma_range_m=SIGMA_RANGE_M)


def draw_from_prior(prior: Custom, param_names, n: int, rng: np.random.Generator):
    """Draw ``n`` truths from ``prior``: poses (n, p) in SI units and sigma (n,) (m).

    Examples
    --------
    >>> q, sigma = draw_from_prior(sbc_prior("chain1"), ("rx", "ry", "phi1"), 5,
    ...                            np.random.default_rng(0))
    >>> q.shape, bool(np.all((sigma >= 0.2e-3) & (sigma <= 2e-3)))
    ((5, 3), True)
    """
    columns = []
    for name in param_names:
        spec = prior.params[name]
        if isinstance(spec, Normal):
            columns.append(spec.mu + spec.sd * rng.standard_normal(n))
        elif isinstance(spec, StudentT):
            columns.append(spec.mu + spec.scale * rng.standard_t(spec.dof, n))
        elif isinstance(spec, Uniform):
            columns.append(rng.uniform(spec.low, spec.high, n))
        else:
            raise TypeError(f"no draw for a {type(spec).__name__} prior")
    low, high = np.log(prior.sigma_range_m)
    return np.column_stack(columns), np.exp(rng.uniform(low, high, n))


def simulate_from_prior(model_name: str, n: int, seed: int = 0):
    """Truths from :func:`sbc_prior` and markers from the B-IK likelihood given them.

    Returns
    -------
    q_true : ndarray, shape (n, p)
    sigma_true : ndarray, shape (n,)
        Marker noise sd (m); for the rotation, the second frame's sd about the
        rotated first frame is ``sqrt(2) sigma``, as its likelihood has it.
    obs : ChainObservation or RotationObservation
    """
    model = model_by_name(model_name)
    rng = check_rng(seed, "sbc", MODEL_NAMES.index(model_name))
    q_true, sigma = draw_from_prior(sbc_prior(model_name), model.param_names, n, rng)
    if model.kind == "chain":
        noise = sigma[:, None, None] * rng.standard_normal((n, model.n_markers, 2))
        return q_true, sigma, ChainObservation(model, chain_markers(q_true, model) + noise)
    plate = model.plate_m @ rotation_matrix(30 * DEG).T
    before = (
        q_true[:, None, :2]
        + plate
        + sigma[:, None, None] * rng.standard_normal((n, model.n_markers, 2))
    )
    # the likelihood given the first frame: residual sd sqrt(2) sigma (both frames noisy)
    after = rotate_about(before, q_true[:, :2], q_true[:, 2])
    residual_sd = sigma / marker_noise_scale(model)
    after = after + residual_sd[:, None, None] * rng.standard_normal((n, model.n_markers, 2))
    return q_true, sigma, RotationObservation(model, before, after)


def thinned(draws: np.ndarray, n_keep: int = N_RANK_DRAWS) -> np.ndarray:
    """``n_keep`` evenly spaced draws per pose, all chains: (n, c, d, ...) -> (n, n_keep, ...)."""
    flat = draws.reshape(draws.shape[0], -1, *draws.shape[3:])
    step = flat.shape[1] // n_keep
    if step < 1:
        raise ValueError(f"{flat.shape[1]} draws per pose, fewer than {n_keep}")
    return flat[:, ::step][:, :n_keep]


def sbc_ranks(
    model_name: str, n_sims: int, seed: int = 0, progress: bool = False, fallback: bool = False
):
    """Rank of every true value among thinned posterior draws under the SBC prior.

    The sampler is the default's first stage (independence Metropolis-Hastings)
    alone unless ``fallback``: under these prior-shaped posteriors a quarter
    of the poses miss its R-hat/ESS thresholds, and resampling them with NUTS
    costs minutes per model instead of seconds. IMH is an exact MCMC on its
    own, so its ranks test the likelihood, the prior and the sampler together.

    Returns
    -------
    DataFrame
        One row per (sim, param), params then ``sigma``: ``model, sim, param,
        rank`` (0..:data:`N_RANK_DRAWS`), ``n_draws``, ``fallback`` (the pose
        was resampled by NUTS) and ``converged`` (the pose's diagnostics passed).
    """
    model = model_by_name(model_name)
    q_true, sigma_true, obs = simulate_from_prior(model_name, n_sims, seed)
    posterior = fit_posterior(
        obs,
        prior=sbc_prior(model_name),
        seed=check_seed(seed, "sbc", MODEL_NAMES.index(model_name), purpose=1),
        progress=progress,
        fallback=fallback,
    )
    draws = thinned(posterior.draws)
    # angle draws are contiguous about their mean: put the truth on that branch
    centre = posterior.draws.mean(axis=(1, 2))
    on_branch = np.where(model.angle_mask, nearest_branch(q_true, centre), q_true)
    ranks = np.sum(draws < on_branch[:, None, :], axis=1)
    sigma_ranks = np.sum(thinned(posterior.sigma_draws) < sigma_true[:, None], axis=1)
    names = model.param_names + ("sigma",)
    all_ranks = np.column_stack([ranks, sigma_ranks])
    converged = posterior.converged()
    fallback = np.asarray(posterior.sample_stats["fallback"], dtype=bool)
    return pd.DataFrame(
        {
            "model": model_name,
            "sim": np.repeat(np.arange(n_sims), len(names)),
            "param": np.tile(names, n_sims),
            "rank": all_ranks.ravel(),
            "n_draws": N_RANK_DRAWS,
            "fallback": np.repeat(fallback, len(names)),
            "converged": np.repeat(converged, len(names)),
        }
    )


def rank_histogram(ranks: pd.DataFrame, n_bins: int = N_BINS) -> pd.DataFrame:
    """Counts of ranks in ``n_bins`` equal bins, with each count's 99% range under uniformity.

    Returns
    -------
    DataFrame
        One row per (model, param, bin): ``bin, rank_low, rank_high`` (inclusive),
        ``count, expected, low99, high99``.
    """
    rows = []
    for (model, param), group in ranks.groupby(["model", "param"], sort=False):
        n_values = int(group["n_draws"].iloc[0]) + 1
        if n_values % n_bins:
            raise ValueError(f"{n_values} rank values do not split into {n_bins} bins")
        width = n_values // n_bins
        counts = np.bincount(group["rank"].to_numpy() // width, minlength=n_bins)
        n = len(group)
        low, high = binomial_bounds(n, 1 / n_bins, 0.99)
        for b, count in enumerate(counts):
            rows.append(
                {
                    "model": model,
                    "param": param,
                    "bin": b,
                    "rank_low": b * width,
                    "rank_high": (b + 1) * width - 1,
                    "count": int(count),
                    "expected": n / n_bins,
                    "low99": low * n,
                    "high99": high * n,
                }
            )
    return pd.DataFrame(rows)


def uniformity_table(ranks: pd.DataFrame, n_bins: int = N_BINS) -> pd.DataFrame:
    """Chi-square test of uniform ranks per (model, param).

    Returns
    -------
    DataFrame
        ``model, param, n, n_bins, chi2, dof, p_value, n_fallback, n_not_converged``.
    """
    histogram = rank_histogram(ranks, n_bins)
    rows = []
    for (model, param), group in histogram.groupby(["model", "param"], sort=False):
        counts = group["count"].to_numpy()
        chi2, p_value = stats.chisquare(counts)
        sims = ranks[(ranks["model"] == model) & (ranks["param"] == param)]
        rows.append(
            {
                "model": model,
                "param": param,
                "n": int(counts.sum()),
                "n_bins": n_bins,
                "chi2": float(chi2),
                "dof": n_bins - 1,
                "p_value": float(p_value),
                "n_fallback": int(sims["fallback"].sum()),
                "n_not_converged": int((~sims["converged"]).sum()),
            }
        )
    return pd.DataFrame(rows)


def plot_rank_histogram(table: pd.DataFrame, ax=None):
    """One rank histogram with its expected count and 99% band under uniformity.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`rank_histogram` for one (model, param).
    """
    from bayesik.validate.plotting import PARAM_LABEL, axes

    ax = axes(ax)
    edges = np.append(table["rank_low"].to_numpy(), table["rank_high"].to_numpy()[-1] + 1)
    ax.axhspan(table["low99"].iloc[0], table["high99"].iloc[0], color="0.88", zorder=0)
    ax.axhline(table["expected"].iloc[0], color="0.5", lw=0.8)
    ax.stairs(table["count"].to_numpy(), edges, fill=True, color="#1f77b4", alpha=0.7)
    param = table["param"].iloc[0]
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xlabel(f"rank of true {PARAM_LABEL.get(param, param)}", fontsize=8)
    ax.tick_params(labelsize=7)
    return ax
