"""Write a fitted recording's files into a folder, all or nothing."""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time

import numpy as np
import pandas as pd

from bayesik.io import OutputFolderError, Recording
from bayesik.io.output import save_figure, staged_output, write_json_atomic
from bayesik.recording.figure import plot_estimates, plot_velocities
from bayesik.recording.lab_outputs import coordinates_of, write_lab_outputs
from bayesik.recording.options import DEFAULT_OPTIONS, FitOptions
from bayesik.recording.run import FitResult, fit_recording, join_parts
from bayesik.recording.status import flag_names
from bayesik.recording.table import reported_parameters


def status_counts(status: pd.Series) -> dict[str, int]:
    """How many frames carry each flag (``ok`` counted as a flag of its own)."""
    counts: dict[str, int] = {}
    for value in status:
        for name in flag_names(value) or ["ok"]:
            counts[name] = counts.get(name, 0) + 1
    return dict(sorted(counts.items()))


def _refuse_inputs_inside(recording: Recording, out_dir) -> None:
    """An input file inside the output folder would be replaced with it: refuse."""
    out = pathlib.Path(out_dir).expanduser().absolute()
    for source in (recording.model_file.source, recording.data.source):
        path = pathlib.Path(source).expanduser().absolute()
        if out == path or out in path.parents:
            raise OutputFolderError(
                f"output folder {out} holds an input, {source}: write the results elsewhere"
            )


def write_fit(
    recording: Recording,
    out_dir,
    options: FitOptions = DEFAULT_OPTIONS,
    config=None,
    overwrite: bool = False,
    parts=None,
    rate_hz: float | None = None,
):
    """Fit ``recording`` and write its outputs into ``out_dir``, all or nothing.

    ``parts``: the recording already fitted in parts (:func:`~bayesik.recording.fit_part`,
    in order, covering it, with ``options``), joined here instead of fitted.
    ``options.trajectory``: the recording is fitted as one trajectory
    (:mod:`bayesik.recording.trajectory`; ``rate_hz`` where the file states no
    frame rate), which adds velocity columns, ``ik_velocity.sto`` and
    ``velocities.png``, and the trajectory's fit to ``config.json``.

    Writes ``estimates.csv``, ``posterior.nc`` (unless LS only),
    ``estimates.png``, the OpenSim files of :mod:`bayesik.recording.lab_outputs`
    and ``config.json`` (``config`` plus what was run). The set is written
    beside ``out_dir`` and lands at once; a folder that holds files is refused
    unless ``overwrite``, and then replaced whole once the new set is complete.

    Returns
    -------
    FitResult
    """
    start = time.perf_counter()
    _refuse_inputs_inside(recording, out_dir)
    with staged_output(out_dir, overwrite=overwrite) as staging:
        posterior_path = staging / "posterior.nc" if options.bayes_every else None
        trajectory = None
        if options.trajectory:
            from bayesik.recording.trajectory import (
                fit_recording_trajectory,
                frame_rate,
                with_frame_rate,
            )

            recording = with_frame_rate(recording, frame_rate(recording, rate_hz))
            trajectory = fit_recording_trajectory(recording, options, None, posterior_path)
            result = trajectory.result
        elif parts is None:
            result = fit_recording(recording, options, posterior_path)
        else:
            result = join_parts(recording, parts, posterior_path)
        result.table.to_csv(staging / "estimates.csv", index=False, float_format="%.10g")
        files = write_lab_outputs(
            staging,
            recording,
            result.table,
            result.residual_m,
            bool(options.bayes_every),
            velocities=trajectory is not None,
        )
        model = recording.model
        names, mask = reported_parameters(recording.model_file)
        source = pathlib.Path(recording.data.source).name
        if trajectory is None:
            how = f"prior {options.prior_name}, sampler {options.sampler}"
            how = how if options.bayes_every else "LS only"
        else:
            fit = trajectory.fit
            how = (
                f"trajectory, order {fit.order}, {fit.residual} residuals, "
                f"{fit.noise} noise sd, sampler {trajectory.posterior.sampler}"
            )
        axes = plot_estimates(result.table, names, mask)
        figure = axes[0].figure
        figure.suptitle(f"{source}: {len(result.table)} frames, {how}", fontsize=9)
        figure.tight_layout()
        save_figure(figure, staging / "estimates.png", dpi=120)
        if trajectory is not None:
            axes = plot_velocities(result.table, names, mask)
            figure = axes[0].figure
            figure.suptitle(f"{source}: velocities, {how}", fontsize=9)
            figure.tight_layout()
            save_figure(figure, staging / "velocities.png", dpi=120)
            files.append("velocities.png")
        result.timings_s["total_s"] = time.perf_counter() - start
        document = dict(config or {})
        document.update(
            {
                "model_kind": model.kind,
                "param_names": list(names),
                "sequence": recording.model_file.sequence,
                "units_in": recording.units,
                "units_out": "m, rad",
                "reference_frame": recording.reference_frame,
                "marker_spacing_ratio": recording.spacing_ratio,
                "n_frames": recording.n_frames,
                "prior": "trajectory smoothness" if trajectory else options.prior_name,
                **({} if trajectory else _prior_statement(options.prior_name)),
                "sampler": options.sampler,
                "seed": options.seed,
                "bayes_every": options.bayes_every,
                "chunk_frames": options.chunk_frames,
                "n_chains": options.n_chains,
                "status_counts": status_counts(result.table["status"]),
                "misfit_sigma_m": options.misfit_sigma_m,
                "residual_independence": result.independence,
                "markers_file": _markers_record(recording),
                "coordinates": [c.record() for c in coordinates_of(recording.model_file)],
                "files": sorted(
                    ["estimates.csv", "estimates.png", "config.json", *files]
                    + (["posterior.nc"] if result.posterior_path else [])
                ),
                "timings_s": result.timings_s,
            }
        )
        if trajectory is not None:
            document["trajectory"] = _trajectory_record(trajectory)
        write_json_atomic(document, staging / "config.json")
    if result.posterior_path is not None:
        out = pathlib.Path(out_dir).expanduser().absolute()
        result = dataclasses.replace(result, posterior_path=out / "posterior.nc")
    return result


def _markers_record(recording: Recording) -> dict:
    """What ``config.json`` says of the marker file: format, rate, labels, plane."""
    data = recording.data
    record = {
        "path": data.source,
        "format": pathlib.Path(data.source).suffix.lower().lstrip("."),
        "rate_hz": data.rate_hz,
    }
    if data.file_labels:
        record["labels"] = dict(zip(recording.model.marker_names, data.file_labels, strict=True))
        record["labels_ignored"] = list(data.ignored_labels)
    plane = recording.model_file.plane
    if plane is not None and data.out_of_plane_m is not None:
        record["plane"] = list(plane.names)
        with np.errstate(invalid="ignore"):
            rms = np.sqrt(np.nanmean(data.out_of_plane_m**2, axis=0))
        record["out_of_plane_rms_mm"] = {
            name: round(float(value) * 1e3, 3)
            for name, value in zip(recording.model.marker_names, rms, strict=True)
        }
    return record


__all__ = ["FitResult", "status_counts", "write_fit"]


def _prior_statement(prior_name: str) -> dict:
    """``{"vague_prior": its statement}`` for the vague prior (its box is data-driven)."""
    if prior_name != "vague":
        return {}
    from bayesik.bayes.priors import Vague

    return {"vague_prior": Vague().statement()}


def _trajectory_record(trajectory) -> dict:
    """What ``config.json`` says of a trajectory fit: its prior, hyperparameters
    (type-II ML point estimates), evidence, convergence and draws."""
    fit, posterior = trajectory.fit, trajectory.posterior
    laplace = fit.laplace
    record = {
        "rate_hz": fit.rate_hz,
        "smoothness_order": fit.order,
        "smoothness_density": dict(zip(fit.param_names, map(float, fit.density), strict=True)),
        "density_units": f"units^2 / s^{2 * fit.order + 1} (rad or m)",
        "sigma_m": fit.sigma_m,
        "noise": fit.noise,
        **_noise_record(fit),
        "residual": fit.residual,
        "rho": fit.rho,
        "log_evidence_by_order": {str(k): float(v) for k, v in fit.evidence_by_order.items()},
        "log_evidence_by_model": {k: float(v) for k, v in fit.evidence_by_model.items()},
        "score_by_model": {k: float(v) for k, v in fit.score_by_model.items()},
        "model_choice": "the highest score: the conditional log evidence less half the log "
        "of its observed marker coordinates per hyperparameter (Schwarz)",
        "converged": bool(laplace.converged),
        "reason": laplace.reason,
        "sampler": posterior.sampler,
        "n_chains": int(posterior.q.shape[0]),
        "n_draws": int(posterior.q.shape[1]),
        "ok": bool(posterior.ok),
        **{k: float(v) for k, v in posterior.diagnostics().items()},
        "imh_diagnostics": posterior.imh_diagnostics,
        "acceptance": [float(a) for a in posterior.acceptance],
        "divergences": int(posterior.divergences),
        "hyperparameters": "type-II maximum likelihood (point estimates; their uncertainty "
        "is not propagated)",
        "warnings": list(trajectory.result.warnings),
    }
    return _finite_or_none(record)


def _noise_record(fit) -> dict:
    """A varying noise sd's knots: their spacing (s) and values (m); ``sigma_m`` is
    then the RMS over frames (each frame's sd is ``sigma_mean`` in estimates.csv)."""
    if fit.noise != "varying":
        return {}
    knot_frames = fit.laplace.spec.noise_knot_frames
    d = fit.laplace.spec.n_coords
    knots = np.exp(np.asarray(fit.laplace.hyper[d:], dtype=float))  # independent residuals: no rho
    return {
        "noise_knot_s": knot_frames / fit.rate_hz,
        "noise_knot_sigma_m": [float(v) for v in knots],
        "sigma_m_range": [float(fit.sigma_t.min()), float(fit.sigma_t.max())],
    }


def _finite_or_none(value):
    """``value`` with every NaN or infinite float (nested) as None: JSON has no NaN."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
