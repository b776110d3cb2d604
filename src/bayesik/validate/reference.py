"""Check 3: the default sampler agrees with a long run of the reference sampler (NUTS).

On the same poses, the default sampler's posterior summaries are compared with
a NUTS run four times as long (16 chains of 1000 draws after 1000 warm-up
steps): each summary's difference over its Monte Carlo standard error,
``z = (default - reference) / sqrt(mcse_default^2 + mcse_reference^2)``, is
approximately standard normal when both are right. The mean's standard error
is ArviZ's ``mcse``; the quantiles' are below.

Compared: the posterior mean, and the 2.5, 25, 50, 75 and 97.5% quantiles of
every parameter and sigma. A standard deviation is reported but not judged:
with 4 markers a chain1 or rotation posterior is close to a Student-t with 5
degrees of freedom, whose sample sd has a heavy-tailed error (its fourth
moment barely exists), so its ESS-based standard error is not trustworthy.
Quantiles carry the same information about spread and keep honest errors.

A quantile's standard error is ``sqrt(p (1 - p) / ESS_p) dQ/dp``, with ArviZ's
quantile ESS and the slope of the sample quantile function taken over
``p +- 3 sqrt(p (1 - p) / ESS_p)`` (:func:`quantile_mcse`), as a secant in the
normal score ``z = Phi^-1(p)`` (``dQ/dp = (dQ/dz) / phi(z)``). In the tails
``Q`` is convex in ``p``, so a secant in ``p`` overstates the slope: at the 2.5
and 97.5% quantiles of 4 x 500 independent draws (RMS over 2000 replicates,
against the exact slope) by 5-6% for a normal and 8% for t5, and by 8% and 12%
where the ESS is half the draws (a wider window); the same order statistics
in ``z`` give 0-1% and 3-4%. On check 6a's rotation (60 poses x 32 seeds at 10
mm) the MCSE over the spread across seeds went from 1.17/1.16 to 1.09/1.09 at
the 2.5/97.5% quantiles; with the exact slope it is 1.02/1.01, so the quantile
ESS is honest for the default sampler's draws and what is left is the slope.
ArviZ's own
``mcse(method="quantile")`` takes that slope over +-1 such widths, about 21 of
2400 draws at a 2.5% quantile. Its error is then noisy enough that, even for
independent draws, ``|z| > 4`` happens 30-60 times as often as for a normal
(measured: ``P(|z| > 4)`` 0.0015-0.004 over normal, t5, t3 and lognormal
draws), and over the hundreds of comparisons here that alone fails a
family-wise bound. The wider slope keeps ``P(|z| > 4)`` at or below 0.001,
with an RMS z of 0.91-1.01, on the same draws (``tests/test_validate_reference.py``
checks it; on its t5 and lognormal draws the RMS z is 1.00 with 7 of 20 000
beyond 4, where the secant in ``p`` gave 0.98 and 5).

Even so, the tails of these z's are heavier than a normal's (for independent
draws ``P(|z| > 4)`` is ~2-4e-4, 4-6 times a normal's: an SE estimated from
the few draws near a tail quantile errs with the quantile itself), so a single
run's largest |z| over hundreds of comparisons exceeds the normal family-wise
bound more often than its nominal 1%: 2 of 40 seed-runs of the four models
(chain1 seed 5 at 4.39 against 4.26; chain3 seed 0 at 5.19 against 4.35; a
40-seed study of that chain3 pose put the default sampler's estimate 0.5 SE
from long NUTS, its spread across seeds equal to its reported SE). Hence
:func:`confirmed_exceedances`: a comparison over the bound is run again, on
the same poses with fresh seeds for both samplers, and counts as a
disagreement only if it is over again, now against the family-wise bound of
the few comparisons rerun (~2.6 for one). A sampler that is wrong there
repeats; a Monte Carlo fluke, at ``P ~ 1e-4`` per comparison, does not.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from scipy import special

from bayesik.bayes import fit_posterior
from bayesik.bayes.quantiles import draw_quantile
from bayesik.kinematics import branch_shift
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.simulate import simulate
from bayesik.validate.stats import bonferroni_level, check_seed, two_sided_z

QUANTILES = (0.025, 0.25, 0.5, 0.75, 0.975)
QUANTILE_SLOPE_WIDTH = 3.0
"""Half-width of the quantile function's slope in :func:`quantile_mcse`, in
standard errors of the probability ``sqrt(p (1 - p) / ESS_p)``."""
REFERENCE_CHAINS = 16
"""Chains of the long NUTS run (each 1000 warm-up + 1000 draws)."""


def _dataset(draws: np.ndarray, sigma_draws: np.ndarray):
    """Pose and sigma draws as one ArviZ dataset with dims (chain, draw, pose, param)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        import arviz as az

    draws = np.concatenate([draws, sigma_draws[..., None]], axis=-1)
    return az, az.convert_to_dataset(np.moveaxis(draws, (1, 2), (0, 1)))


def _mcse_sd(az, data) -> np.ndarray:
    """ArviZ's MCSE of the sd, with ArviZ's Numba path off: with Numba installed
    (bayesik's diagnostics use it) ArviZ 0.2x takes that path, whose
    ``float()`` of a 1-element array NumPy 2 refuses (TypeError) for data with
    more dimensions than chain and draw. The NumPy path gives the same numbers."""
    was_on = az.Numba.numba_flag
    az.Numba.disable_numba()
    try:
        return az.mcse(data, method="sd")["x"].values
    finally:
        if was_on:
            az.Numba.enable_numba()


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
    ordered = np.sort(flat, axis=0)
    for p in QUANTILES:
        ess = az.ess(data, method="quantile", prob=p)["x"].values
        out[f"q{p}"] = (draw_quantile(flat, p, axis=0), quantile_mcse(ordered, p, ess))
    out["sd"] = (flat.std(axis=0, ddof=1), _mcse_sd(az, data))
    return out


def _sorted_quantile(ordered: np.ndarray, prob: np.ndarray) -> np.ndarray:
    """``np.quantile`` (linear) of draws sorted along axis 0, a probability per column."""
    position = (len(ordered) - 1) * prob
    low = np.floor(position).astype(int)
    high = np.minimum(low + 1, len(ordered) - 1)
    below = np.take_along_axis(ordered, low[None], axis=0)[0]
    above = np.take_along_axis(ordered, high[None], axis=0)[0]
    return below + (position - low) * (above - below)


def quantile_mcse(
    ordered: np.ndarray, prob: float, ess: np.ndarray, width: float = QUANTILE_SLOPE_WIDTH
) -> np.ndarray:
    """Monte Carlo SE of the ``prob`` sample quantile: ``sqrt(p (1 - p) / ess) dQ/dp``.

    ``ordered`` (draws, ...) sorted along axis 0 (chains pooled), ``ess`` the
    quantile ESS of each column. ``dQ/dp`` is the slope of the sample quantile
    function between ``p +- width`` standard errors of ``p`` (clipped to the
    sample), wide enough to be stable in the tails (see the module doc), and
    at most half of ``min(p, 1 - p)``: a secant reaching the sample's extremes
    (a 2.5% quantile at a tail ESS of ~100) overstates the slope of a convex
    tail, by 27 times for a CoR with tails out to its 1 km box. The secant is
    taken in the normal score ``z = Phi^-1(p)`` and scaled by ``1 / phi(z_p)``:
    exact for a normal, and far less biased than a secant in ``p`` for any
    tail close to one (the module doc has the numbers).
    """
    ess = np.asarray(ess, dtype=float)
    half = np.minimum(width * np.sqrt(prob * (1 - prob) / ess), 0.5 * min(prob, 1 - prob))
    n = len(ordered)
    low = np.maximum(prob - half, 0.5 / n)
    high = np.minimum(prob + half, 1 - 0.5 / n)
    rise = _sorted_quantile(ordered, high) - _sorted_quantile(ordered, low)
    score = special.ndtri(prob)
    density = np.exp(-0.5 * score**2) / np.sqrt(2 * np.pi)  # phi(z_p) = dp/dz
    slope = rise / (special.ndtri(high) - special.ndtri(low)) / density
    return np.sqrt(prob * (1 - prob) / ess) * slope


def compare_samplers(
    model_name: str,
    n_poses: int = 20,
    seed: int = 0,
    sampler: str = "default",
    reference_chains: int = REFERENCE_CHAINS,
    replicate: int = 0,
    poses=None,
) -> pd.DataFrame:
    """The default sampler against long NUTS runs on ``n_poses`` poses of the code-2021 design.

    ``replicate`` > 0 runs both samplers again on the same poses with fresh
    seeds (:func:`confirmed_exceedances`); ``poses`` (indices) fits only those
    of the ``n_poses`` (their draws are the ones they have in the whole batch).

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
    pose_ids = np.arange(n_poses) if poses is None else np.asarray(poses)
    obs = obs.subset(pose_ids)
    purpose = 1 + 2 * replicate  # replicate 0: the sampler seeds 1 and 2
    ours = fit_posterior(
        obs,
        sampler=sampler,
        seed=check_seed(seed, "reference", index, purpose),
        pose_ids=pose_ids,
    )
    reference = fit_posterior(
        obs,
        sampler="nuts",
        n_chains=reference_chains,
        seed=check_seed(seed, "reference", index, purpose + 1),
        pose_ids=pose_ids,
    )
    # put the reference's angle draws on our branch (both are contiguous)
    ours_mean, reference_mean = ours.draws.mean(axis=(1, 2)), reference.draws.mean(axis=(1, 2))
    shift = np.where(model.angle_mask, branch_shift(reference_mean, ours_mean), 0.0)
    ours_stats = summaries(ours.draws, ours.sigma_draws)
    reference_stats = summaries(reference.draws + shift[:, None, None, :], reference.sigma_draws)
    names = model.param_names + ("sigma",)
    rows = []
    ours_ok, reference_ok = ours.converged(), reference.converged()
    for stat, (value, mcse) in ours_stats.items():
        ref_value, ref_mcse = reference_stats[stat]
        z = (value - ref_value) / np.sqrt(mcse**2 + ref_mcse**2)
        for i, pose in enumerate(pose_ids):
            for j, name in enumerate(names):
                rows.append(
                    {
                        "model": model_name,
                        "pose": int(pose),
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
                        "replicate": replicate,
                    }
                )
    return pd.DataFrame(rows)


def exceedances(table: pd.DataFrame, level: float = 0.99) -> pd.DataFrame:
    """The judged rows of one model's :func:`compare_samplers` table over the
    family-wise ``level`` bound on |z| (Bonferroni over its judged rows)."""
    judged = table[table["judged"]]
    z_max = two_sided_z(bonferroni_level(level, len(judged)))
    return judged[judged["z"].abs() > z_max]


def confirmed_exceedances(
    table: pd.DataFrame,
    seed: int = 0,
    reference_chains: int = REFERENCE_CHAINS,
    level: float = 0.99,
    sampler: str = "default",
    n_poses: int | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(over, rerun)`` for one model's :func:`compare_samplers` table (``seed``,
    ``reference_chains``, ``sampler`` and ``n_poses`` as it was made with;
    ``n_poses`` defaults to the table's).

    ``rerun`` holds the same comparisons as the table's exceedances
    (:func:`exceedances`), made again on their poses with fresh seeds for both
    samplers (``replicate=1``; empty when nothing exceeded), and ``over`` those
    of them over the family-wise ``level`` bound of the rerun's own
    comparisons (Bonferroni over their number): the disagreements.
    """
    first = exceedances(table, level)
    if first.empty:
        return first, first
    poses = np.unique(first["pose"])
    again = compare_samplers(
        table["model"].iloc[0],
        n_poses=n_poses or int(table["pose"].max()) + 1,
        seed=seed,
        sampler=sampler,
        reference_chains=reference_chains,
        replicate=1,
        poses=poses,
    )
    keys = ["pose", "param", "stat"]
    rerun = again.merge(first[keys], on=keys)
    return disagreements(table, rerun, level)[1], rerun


def disagreements(
    table: pd.DataFrame, rerun: pd.DataFrame | None = None, level: float = 0.99
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(first, over)`` of :func:`compare_samplers` rows of one or more models:
    ``first`` the exceedances of each model (:func:`exceedances`), ``over``
    the rows of ``rerun`` (:func:`confirmed_exceedances`) over the family-wise
    ``level`` bound of that model's rerun comparisons, or ``first`` itself
    when there is no ``rerun`` (an exceedance not run again stands)."""
    first = pd.concat(
        [table.iloc[:0]] + [exceedances(rows, level) for _, rows in table.groupby("model")]
    )
    if rerun is None:
        return first, first
    bound = rerun.groupby("model")["z"].transform(
        lambda z: two_sided_z(bonferroni_level(level, len(z)))
    )
    return first, rerun[rerun["z"].abs() > bound]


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
