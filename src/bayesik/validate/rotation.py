"""Check 4: the rotation estimators respect the geometry of the plane.

*Invariance.* Moving the whole scene (CoR and both frames of markers) by a
rigid motion ``x -> R(alpha) x + t`` must move each estimated CoR the same way
and leave the estimated angle alone, so that the errors, measured in the
scene's own frame, do not change. Söderkvist, Halvorsen and ``ls`` are
deterministic: they must agree to rounding. B-IK is random; with the same seed
a translated scene gives the same draws shifted (its Laplace standardisation
and the vague prior's box both move with the LS estimate), up to rounding in
accept/reject decisions; a rotated scene rotates the Laplace covariance, whose
Cholesky factor is not rotated with it, so the draws differ and the estimates
agree only within Monte Carlo error.

*Conditioning.* Linearised, the residual ``after - r - R (before - r)`` is iid
with sd ``sqrt(2) sigma`` (both frames are noisy), so the CoR error of an
efficient estimator has covariance ``2 sigma^2 [(J^T J)^-1]_rr``. Its ``r``
block of ``J`` is ``I - R(dphi)``, whose singular values are ``2 sin(dphi / 2)``:
the CoR error grows like ``1 / dphi`` as the rotation shrinks.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik import ls
from bayesik.bayes import fit_posterior
from bayesik.kinematics import rotate_about, rotation_matrix
from bayesik.models import RotationModel
from bayesik.observation import RotationObservation
from bayesik.simulate import DESIGNS, simulate
from bayesik.study.scoring import errors
from bayesik.units import DEG
from bayesik.validate.stats import check_rng, check_seed

LS_METHODS = ("soderkvist", "halvorsen", "ls")

TRANSFORMS = {
    "translate": ((0.8, -0.5), 0.0),
    "rotate": ((0.0, 0.0), 70 * DEG),
    "rotate+translate": ((-1.2, 0.7), -130 * DEG),
}
"""Rigid motions of the scene: translation (m) and rotation about the origin (rad)."""

DPHI_DEG = (3, 5, 10, 20, 30, 45, 60, 90)
"""Rotation angles of the conditioning sweep (deg)."""

SIGMA_M = 1e-3
"""Marker noise sd of the conditioning sweep (m)."""


def move_scene(obs: RotationObservation, translation, angle_rad: float) -> RotationObservation:
    """Both frames of ``obs`` moved by ``x -> R(angle) x + translation``."""
    rotation = rotation_matrix(angle_rad)
    t = np.asarray(translation, dtype=float)
    return RotationObservation(
        obs.model,
        obs.markers_before_m @ rotation.T + t,
        obs.markers_after_m @ rotation.T + t,
    )


def move_back(q: np.ndarray, translation, angle_rad: float) -> np.ndarray:
    """Estimates made in the moved scene, expressed in the original one: CoR ``R^T (r - t)``."""
    rotation = rotation_matrix(angle_rad)
    cor = (q[:, :2] - np.asarray(translation, dtype=float)) @ rotation
    return np.column_stack([cor, q[:, 2]])


def _estimates(obs: RotationObservation, seed: int, methods) -> dict:
    out = {}
    for method in methods:
        if method == "bayes":
            posterior = fit_posterior(obs, seed=seed)
            # Monte Carlo standard error of each posterior mean (sd / sqrt(bulk ESS))
            mcse = posterior.sd / np.sqrt(posterior.ess_bulk[:, :-1])
            fallback = np.asarray(posterior.sample_stats["fallback"], dtype=bool)
            out[method] = (posterior.mean, (mcse, fallback))
        else:
            out[method] = (ls.estimate(method, obs).q, None)
    return out


def invariance_table(
    n_sims: int = 64, seed: int = 0, methods=LS_METHODS + ("bayes",), transforms=None
) -> pd.DataFrame:
    """How much each estimate changes when the scene is moved rigidly.

    Parameters
    ----------
    n_sims : int
        Simulations of the code-2021 rotation design (CoR at the origin).
    seed : int
    methods : sequence of str
        Rotation LS methods and/or ``bayes`` (vague prior, default sampler).
    transforms : dict, optional
        Name to ``(translation_m, angle_rad)``; default :data:`TRANSFORMS`.

    Returns
    -------
    DataFrame
        One row per (method, transform, param): ``max_abs_change`` (of the
        estimate moved back, m or rad), ``max_abs_error`` (of the original
        estimate, for scale), ``max_abs_error_change`` (of |error|) and, for
        ``bayes``, ``max_z`` (the change over its Monte Carlo standard error
        ``sqrt(mcse_1^2 + mcse_2^2)``; NaN otherwise), and
        ``max_abs_change_not_fallback`` over the ``n_not_fallback`` poses that
        neither B-IK run resampled with NUTS (all poses for the LS methods):
        NUTS amplifies rounding into different trajectories, so only the
        independence sampler's draws can repeat to rounding.
    """
    transforms = TRANSFORMS if transforms is None else transforms
    model = RotationModel()
    truth, obs = simulate(model, "code-2021", n_sims, seed=check_seed(seed, "rotation"), stream=0)
    bayes_seed = check_seed(seed, "rotation", purpose=1)
    original = _estimates(obs, bayes_seed, methods)
    rows = []
    for name, (translation, angle) in transforms.items():
        moved = _estimates(move_scene(obs, translation, angle), bayes_seed, methods)
        for method in methods:
            q0, extra0 = original[method]
            q1, extra1 = moved[method]
            mcse0, fallback0 = extra0 if extra0 is not None else (None, None)
            mcse1, fallback1 = extra1 if extra1 is not None else (None, None)
            back = move_back(q1, translation, angle)
            change = np.abs(errors(back, q0, model.angle_mask))
            error0 = np.abs(errors(q0, truth.q, model.angle_mask))
            error1 = np.abs(errors(back, truth.q, model.angle_mask))
            z = np.full(change.shape, np.nan)
            imh = np.ones(len(change), dtype=bool)
            if mcse0 is not None:
                imh = ~(fallback0 | fallback1)
                # the moved run's standard errors are along its own axes: carry
                # their variances back through R^T (cross terms neglected)
                c2, s2 = np.cos(angle) ** 2, np.sin(angle) ** 2
                var1 = mcse1**2
                mcse1_back = np.sqrt(
                    np.column_stack(
                        [c2 * var1[:, 0] + s2 * var1[:, 1], s2 * var1[:, 0] + c2 * var1[:, 1]]
                        + [var1[:, 2]]
                    )
                )
                z = change / np.sqrt(mcse0**2 + mcse1_back**2)
            for j, param in enumerate(model.param_names):
                rows.append(
                    {
                        "method": method,
                        "transform": name,
                        "translation_m": f"({translation[0]:g}, {translation[1]:g})",
                        "angle_deg": angle / DEG,
                        "param": param,
                        "n": n_sims,
                        "max_abs_change": float(np.nanmax(change[:, j])),
                        "max_abs_error": float(np.nanmax(error0[:, j])),
                        "max_abs_error_change": float(np.nanmax(np.abs(error1 - error0)[:, j])),
                        "max_z": float(np.nanmax(z[:, j])) if mcse0 is not None else np.nan,
                        "n_not_fallback": int(imh.sum()),
                        "max_abs_change_not_fallback": float(np.max(change[imh, j], initial=0.0)),
                    }
                )
    return pd.DataFrame(rows)


def _rotation_scene(dphi_rad: float, n: int, sigma_m: float, rng: np.random.Generator):
    """``n`` noisy two-frame observations of the design's segment turned by ``dphi``."""
    design = DESIGNS["code-2021"]
    model = RotationModel()
    cor = np.asarray(design.cor_true_m)
    before = cor + model.plate_m @ rotation_matrix(design.phi0_rad).T
    after = rotate_about(before, cor, dphi_rad)
    noise = sigma_m * rng.standard_normal((2, n, model.n_markers, 2))
    obs = RotationObservation(model, before + noise[0], after + noise[1])
    return obs, np.array([cor[0], cor[1], dphi_rad]), before


def first_order_cor_rms(before: np.ndarray, q: np.ndarray, sigma_m: float) -> float:
    """RMS CoR error of an efficient estimator, ``sqrt(tr 2 sigma^2 [(J^T J)^-1]_rr)`` (m).

    ``J`` is the Jacobian of ``r + R(dphi) (before - r)`` at the true ``q`` and
    noise-free ``before`` (k, 2); the factor 2 is the noise of both frames.
    """
    cor, dphi = q[:2], q[2]
    rotation = rotation_matrix(dphi)
    arm = (before - cor) @ rotation.T
    jacobian = np.zeros((len(before), 2, 3))
    jacobian[:, :, :2] = np.eye(2) - rotation
    jacobian[:, 0, 2] = -arm[:, 1]
    jacobian[:, 1, 2] = arm[:, 0]
    jacobian = jacobian.reshape(-1, 3)
    covariance = 2 * sigma_m**2 * np.linalg.inv(jacobian.T @ jacobian)
    return float(np.sqrt(np.trace(covariance[:2, :2])))


def cor_error_vs_dphi(
    dphi_deg=DPHI_DEG,
    n_sims: int = 2000,
    n_bayes: int = 128,
    sigma_m: float = SIGMA_M,
    seed: int = 0,
    methods=LS_METHODS + ("bayes",),
    bayes_min_dphi_deg: float = 10.0,
) -> pd.DataFrame:
    """CoR error of each method against the rotation angle, beside first-order theory.

    Parameters
    ----------
    dphi_deg : sequence of float
        Rotation angles (deg).
    n_sims : int
        Simulations per angle for the LS methods.
    n_bayes : int
        Simulations per angle for B-IK (the first ``n_bayes`` of the same ones).
    bayes_min_dphi_deg : float
        B-IK runs only from this angle up: below it the CoR's sd (tens of mm)
        grows towards the vague prior's box (+-1 km where the turn is under 6 sd
        from zero), its posterior has tails out to it and is no longer
        comparable with first-order theory (and NUTS, in those tails, is slow).
    sigma_m : float
    seed : int

    Returns
    -------
    DataFrame
        One row per (method, dphi_deg): ``n, rms_cor_error_m`` (root mean
        square of |r_hat - r|), its standard error ``rms_se_m`` (delta method),
        ``median_cor_error_m``, ``theory_rms_m`` (:func:`first_order_cor_rms`)
        and ``ratio`` (rms / theory).
    """
    rng = check_rng(seed, "rotation", 1)
    rows = []
    scenes = [_rotation_scene(d * DEG, n_sims, sigma_m, rng) for d in dphi_deg]
    results = {m: [] for m in methods}
    for method in methods:
        if method == "bayes":
            kept = [i for i, d in enumerate(dphi_deg) if d >= bayes_min_dphi_deg]
            stacked = RotationObservation(
                RotationModel(),
                np.concatenate([scenes[i][0].markers_before_m[:n_bayes] for i in kept]),
                np.concatenate([scenes[i][0].markers_after_m[:n_bayes] for i in kept]),
            )
            mean = fit_posterior(stacked, seed=check_seed(seed, "rotation", 1, purpose=1)).mean
            parts = dict(zip(kept, np.split(mean, len(kept)), strict=True))
            results[method] = [parts.get(i) for i in range(len(scenes))]
        else:
            results[method] = [ls.estimate(method, obs).q for obs, _, _ in scenes]
    for method in methods:
        for d, (_, q_true, before), q_hat in zip(dphi_deg, scenes, results[method], strict=True):
            if q_hat is None:
                continue
            squared = np.sum((q_hat[:, :2] - q_true[:2]) ** 2, axis=-1)
            rms = np.sqrt(np.mean(squared))
            # the delta method's SE of the RMS; undefined for one simulation (--quick)
            spread = np.std(squared, ddof=1) if len(squared) > 1 else np.nan
            rows.append(
                {
                    "method": method,
                    "dphi_deg": float(d),
                    "n": len(squared),
                    "sigma_m": sigma_m,
                    "rms_cor_error_m": rms,
                    "rms_se_m": spread / np.sqrt(len(squared)) / (2 * rms),
                    "median_cor_error_m": float(np.median(np.sqrt(squared))),
                    "theory_rms_m": first_order_cor_rms(before, q_true, sigma_m),
                }
            )
    table = pd.DataFrame(rows)
    return table.assign(ratio=table["rms_cor_error_m"] / table["theory_rms_m"])


def plot_cor_error_vs_dphi(table: pd.DataFrame, ax=None):
    """RMS CoR error against the rotation angle (log-log), per method, with the theory line.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`cor_error_vs_dphi`.
    """
    from bayesik.validate.plotting import METHOD_STYLE, axes

    ax = axes(ax)
    theory = table.drop_duplicates("dphi_deg").sort_values("dphi_deg")
    ax.plot(
        theory["dphi_deg"],
        1e3 * theory["theory_rms_m"],
        "k--",
        lw=1,
        label=r"first order, $\sqrt{2}\sigma$",
    )
    methods = list(dict.fromkeys(table["method"]))
    for k, method in enumerate(methods):
        rows = table[table["method"] == method].sort_values("dphi_deg")
        style = METHOD_STYLE.get(method, {"label": method})
        x = rows["dphi_deg"] * (1 + 0.025 * (k - (len(methods) - 1) / 2))
        ax.errorbar(
            x,
            1e3 * rows["rms_cor_error_m"],
            yerr=2e3 * rows["rms_se_m"],
            fmt="o-",
            ms=3,
            lw=1,
            capsize=2,
            label=f"{style['label']} (n={rows['n'].iloc[0]})",
            color=style.get("color"),
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"rotation $\Delta\phi$ (deg)")
    ax.set_ylabel("RMS CoR error (mm)")
    ax.legend(fontsize=7)
    return ax
