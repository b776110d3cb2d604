"""Fit a 3D cluster's recording frame by frame: Gauss-Newton on SO(3), B-IK, a status per frame.

The 3D counterpart of :mod:`bayesik.recording.run`, called by
:func:`~bayesik.recording.fit_recording` for ``kind = "rigid3d"``. For each
chunk of frames:

1. **LS** (:func:`bayesik.ls.rigid3d.gauss_newton_fit`, from the SVD rotation):
   the rigid fit's residual has one minimum, so no further starts are made.
   The table reports the rotation as the model file's Cardan/Euler angles
   (``sequence``, rad; sd by the delta method from the tangent-space Laplace
   covariance), as a quaternion and by its angle, and the translation (m).
2. **Identifiability.** Fewer than three markers off one line (two, not in
   line with the centre, ``about`` a point) leave the pose undetermined: NaN
   and ``unidentifiable``.
3. **B-IK** (:func:`bayesik.bayes.rigid3d.fit_rigid3d_posterior`): the
   posterior on SO(3), summarised as SO(3) allows (the projected mean rotation
   and its angles, the angles' intervals from each draw on the branch nearest
   the mean, the credible cone about the mean), and written to the posterior
   file as the draws of the angles, the translation and sigma. Diagnostics
   (R-hat, ESS) are those of the reported angles.

Flags are those of :mod:`bayesik.recording.status`, plus ``gimbal-lock``
where the estimate or a draw is near the sequence's lock.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from bayesik.bayes.posterior import Posterior
from bayesik.kinematics import so3
from bayesik.ls import LSFit
from bayesik.ls import rigid3d as ls_rigid3d
from bayesik.models import marker_noise_scale
from bayesik.recording import status
from bayesik.recording.options import BAYES_BATCH
from bayesik.recording.table import (
    FrameTable,
    put_posterior_columns,
    record_ls_common,
    reported_parameters,
)

CLUSTER_COLUMNS = (
    "qw_ls",
    "qx_ls",
    "qy_ls",
    "qz_ls",
    "qw_mean",
    "qx_mean",
    "qy_mean",
    "qz_mean",
    "angle_ls",
    "angle_ci_low",
    "angle_ci_high",
    "cone_radius",
    "gimbal_margin",
)
"""A 3D cluster's columns beside each reported parameter's: its rotation as a
quaternion (scalar first, ``w >= 0``) of the LS estimate and of the mean
rotation; the rotation angle of the LS estimate and its 95% interval (rad); the
95% credible cone about the mean rotation (rad); and the smallest distance
(rad) of the estimate or any draw from the sequence's gimbal lock."""

DELTA_STEP_RAD = 1e-6
"""Step of the central differences that carry the tangent covariance to the angles."""


def angles_and_sd(rotation: np.ndarray, cov: np.ndarray | None, sequence: str):
    """The angles of ``rotation`` (n, 3, 3) in ``sequence`` (rad) and their sd from the
    covariance ``cov`` (n, >=3, >=3) of ``w`` in ``R = rotation exp([w]x)``, by
    central differences (delta method); NaN sd where ``cov`` is None or NaN."""
    angles = so3.euler_from_matrix(rotation, sequence)
    if cov is None:
        return angles, np.full(angles.shape, np.nan)
    steps = DELTA_STEP_RAD * np.eye(3)
    plus = so3.euler_from_matrix(rotation[:, None] @ so3.exp(steps), sequence)
    minus = so3.euler_from_matrix(rotation[:, None] @ so3.exp(-steps), sequence)
    difference = (plus - minus + np.pi) % (2 * np.pi) - np.pi
    jacobian = np.swapaxes(difference, -1, -2) / (2 * DELTA_STEP_RAD)  # d angle_i / d w_j
    variance = np.einsum("nij,njk,nik->ni", jacobian, cov[:, :3, :3], jacobian)
    return angles, np.sqrt(variance)


def ls_fit(obs) -> tuple[LSFit, object]:
    """Gauss-Newton for every frame of ``obs``, as the flags of
    :mod:`~bayesik.recording.status` read it (in the sampler's parameters: ``w =
    0`` about the estimate, then ``t``), and the fit itself."""
    fit = ls_rigid3d.gauss_newton_fit(obs.local_m, obs.markers_m, about=obs.model.about_m)
    n = obs.n_poses
    result = fit.in_tangent(obs.model.param_names)
    undetermined = ~np.isfinite(fit.rss)[:, None]
    result = dataclasses.replace(result, q=np.where(undetermined, np.nan, result.q))
    k = np.all(np.isfinite(obs.markers_m), axis=-1).sum(axis=-1)
    never = np.zeros(n, dtype=bool)
    lsfit = LSFit(
        result=result,
        start=np.full(n, "svd", dtype=object),
        rss_plate_fit=fit.rss,
        local_minimum=never,
        stalled=never,
        second_chi2=np.full(n, np.inf),
        second_start=np.full(n, "", dtype=object),
        jtj=fit.jtj,
        n_coords=3 * k,
    )
    return lsfit, fit


def record_ls(table: FrameTable, frames, obs, model_file, options):
    """Write the LS columns and flags of ``frames``; returns the fit as the flags read
    it (:class:`~bayesik.ls.LSFit`), the fit itself, and the frames B-IK can sample."""
    lsfit, fit = ls_fit(obs)
    model = obs.model
    names, _ = reported_parameters(model_file)
    present = np.all(np.isfinite(obs.markers_m), axis=-1)
    singular = ~np.isfinite(fit.rss)
    angles, angles_sd = angles_and_sd(fit.rotation, fit.cov, model_file.sequence)
    for j, name in enumerate(names[:3]):
        table.put(f"{name}_ls", frames, angles[:, j])
        table.put(f"{name}_ls_sd", frames, angles_sd[:, j])
    if model.about_m is None:
        sd = np.sqrt(np.diagonal(fit.cov, axis1=-2, axis2=-1))[:, 3:]
        for j, name in enumerate(names[3:]):
            table.put(f"{name}_ls", frames, fit.translation[:, j])
            table.put(f"{name}_ls_sd", frames, sd[:, j])
    quaternion = so3.quaternion_from_matrix(fit.rotation)
    for j, axis in enumerate("wxyz"):
        table.put(f"q{axis}_ls", frames, quaternion[:, j])
    table.put("angle_ls", frames, so3.angle(fit.rotation))
    table.put("gimbal_margin", frames, so3.lock_margin(angles[:, 1], model_file.sequence))
    predicted = np.einsum("nij,nkj->nki", fit.rotation, obs.local_m) + _translation(fit, obs)
    residual = np.where(present[..., None], obs.markers_m - predicted, np.nan)
    eligible = record_ls_common(table, frames, lsfit, model, present, singular, residual, options)
    return lsfit, fit, eligible


def _translation(fit, obs) -> np.ndarray:
    """Each frame's translation (n, 1, 3): the fit's, or ``p - R p`` about a centre ``p``."""
    if obs.model.about_m is None:
        return fit.translation[:, None]
    about = obs.model.about_m
    return (about - np.einsum("nij,j->ni", fit.rotation, about))[:, None]


def sample(obs, index, frames, options, fit):
    """B-IK of frames ``frames[index]`` of ``obs``, about their LS ``fit`` (the
    :class:`~bayesik.ls.rigid3d.RigidPose3DResult` of ``obs``)."""
    from bayesik.bayes.rigid3d import fit_rigid3d_posterior

    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return fit_rigid3d_posterior(
            obs.subset(index),
            prior=options.prior,
            sampler=options.sampler,
            seed=options.seed,
            pose_ids=frames[index],
            n_chains=options.n_chains,
            chunk_size=BAYES_BATCH,
            progress=False,
            fit=fit.subset(index),
        )


def reported_posterior(posterior, model_file) -> tuple[Posterior, np.ndarray, np.ndarray]:
    """The posterior in the reported parameters: each draw's angles in the model
    file's sequence, taken on the branch nearest the mean rotation's, then the
    translation; with the mean rotation's angles (n, 3) and each frame's
    smallest distance from gimbal lock over its draws (rad). sigma is the marker
    noise sd: relative to a reference frame, the residual sd over ``sqrt(2)``."""
    names, mask = reported_parameters(model_file)
    mean, draws, margin = posterior.euler_draws(model_file.sequence)
    engine = posterior.posterior
    if len(names) > 3:
        draws = np.concatenate([draws, engine.draws[..., 3:]], axis=-1)
    reported = Posterior(
        sampler=engine.sampler,
        prior=engine.prior,
        param_names=names,
        angle_mask=mask,
        draws=draws,
        sigma_draws=engine.sigma_draws * marker_noise_scale(model_file.model),
        duration_s=engine.duration_s,
        compile_s=engine.compile_s,
        sample_stats=dict(engine.sample_stats),
    )
    return reported, mean, margin


def record_bayes(table: FrameTable, frames, posterior, ls_q, model_file, options) -> Posterior:
    """Write the B-IK columns and flags of ``frames`` (``ls_q``: their LS estimates in
    the sampler's parameters); returns the reported posterior (the draws the
    posterior file keeps)."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        verdict = status.bayes_frames(posterior.posterior, ls_q, options.prior_name)
        withhold = verdict.failed | verdict.disagree
        reported, mean_angles, margin = reported_posterior(posterior, model_file)
        mean = reported.mean.copy()
        mean[:, :3] = mean_angles  # the mean rotation's, not a mean of angles
        put_posterior_columns(table, frames, reported, withhold, mean)
        quaternion = so3.quaternion_from_matrix(posterior.mean_rotation())
        for j, axis in enumerate("wxyz"):
            table.put(f"q{axis}_mean", frames, np.where(withhold, np.nan, quaternion[:, j]))
        angle = posterior.angle_interval(0.95)
        table.put("angle_ci_low", frames, np.where(withhold, np.nan, angle[:, 0]))
        table.put("angle_ci_high", frames, np.where(withhold, np.nan, angle[:, 1]))
        cone = posterior.cone_radius(0.95)
        table.put("cone_radius", frames, np.where(withhold, np.nan, cone))
        table.put("gimbal_margin", frames, np.fmin(table.get("gimbal_margin", frames), margin))
        for flag in status.flags_of("bayes"):
            table.flag(flag, frames, verdict)
    return reported


def flag_gimbal(table: FrameTable, frames, sequence: str) -> None:
    """Flag the frames whose estimate or draws come near gimbal lock of ``sequence``."""
    (flag,) = status.flags_of("cluster")
    table.flag(flag, frames, status.GimbalFrames(table.get("gimbal_margin", frames), sequence))
