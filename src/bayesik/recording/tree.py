"""``bayesik fit`` for a 3D kinematic tree (a ``.bioMod`` model) on a TRC or C3D recording.

Frame by frame: LS (:func:`bayesik.ls.tree.fit_tree_ls`, its two starts), then
B-IK (:func:`bayesik.bayes.tree.fit_tree_posterior`) on the frames whose
coordinates the markers present determine, in chunks of frames. Written into
the output folder, all or nothing (as for the planar models):

- ``estimates.csv``: per frame ``frame``, ``time``, ``status``,
  ``markers_present``, ``sigma_ls`` (m), ``sigma_mean``, ``sigma_ci_low``,
  ``sigma_ci_high``, and per coordinate, in the model's order, ``<c>_ls``,
  ``<c>_ls_sd``, ``<c>_mean``, ``<c>_sd``, ``<c>_ci_low``, ``<c>_ci_high``,
  ``<c>_rhat``, ``<c>_ess_bulk`` (m, rad);
- ``ik.mot`` (posterior mean), ``ik_ls.mot`` (LS): one column per degree of
  freedom in the ``.bioMod``'s order, rotations in degrees, translations in
  metres, as the ``.bioMod``'s ``// bayesik reported:`` lines report them
  (``sign * (q - zero)``, under their names; raw where none is given), and
  those also as ``estimates.csv``'s ``<name>_deg_ls``, ``_mean``, ``_ci_low``,
  ``_ci_high`` columns; ``ik_sd.sto``; ``ik_marker_errors.sto`` and ``marker_residuals.csv``
  (:func:`bayesik.recording.lab_outputs.write_storage_files`);
- ``posterior.nc`` (ArviZ InferenceData: the draws, with ``observed_data``);
- ``estimates.png`` and ``config.json``.

A frame's ``status`` is ``ok`` or its flags, with the names and meanings of
the planar fit's (:mod:`bayesik.recording.status`): ``missing``,
``unidentifiable`` (the coordinates the markers present leave undetermined:
NaN, and no B-IK), ``noise-undetermined``, ``ls-not-converged``,
``ls-local-minimum`` (the two starts found different minima; the better is
kept), ``misfit``, ``bayes-not-converged``, ``bayes-low-ess``,
``gimbal-lock`` (a three-rotation joint's middle angle within 10 deg of lock)
and ``poor-fit``.
"""

from __future__ import annotations

import pathlib
import time
import warnings

import numpy as np
import pandas as pd

from bayesik.bayes.quantiles import draw_quantile
from bayesik.kinematics import so3
from bayesik.kinematics.tree import TreeModel, tree_markers
from bayesik.recording.options import DEFAULT_OPTIONS, FitOptions
from bayesik.recording.status import (
    NOISE_FREE_M,
    POOR_FIT_FACTOR,
    SEPARATOR,
)

LOW_ESS = 400.0
"""Bulk ESS below this flags ``bayes-low-ess`` (as for the planar fits)."""


def _flags_of(frames: int) -> list[list[str]]:
    return [[] for _ in range(frames)]


def _names(names) -> str:
    return ", ".join(names)


def fit_tree_frames(
    model: TreeModel, markers: np.ndarray, options: FitOptions, posterior_path=None
):
    """LS and B-IK of every frame; returns ``(table, residual_m, posterior_written)``.

    ``markers`` (n_frames, n_markers, 3) in the model's marker order (m, NaN missing).
    """
    from bayesik.bayes.tree import TreePrior, fit_tree_posterior
    from bayesik.ls import undetermined_parameters
    from bayesik.ls.laplace import is_singular
    from bayesik.ls.tree import fit_tree_ls
    from bayesik.recording.posterior_file import PosteriorWriter
    from bayesik.recording.run import progress_bar

    n = len(markers)
    p = model.n_params
    names = model.param_names
    columns = {"markers_present": np.zeros(n), "sigma_ls": np.full(n, np.nan)}
    for suffix in ("mean", "ci_low", "ci_high"):
        columns[f"sigma_{suffix}"] = np.full(n, np.nan)
    for name in names:
        for suffix in ("ls", "ls_sd", "mean", "sd", "ci_low", "ci_high", "rhat", "ess_bulk"):
            columns[f"{name}_{suffix}"] = np.full(n, np.nan)
    flags = _flags_of(n)
    residual = np.full(markers.shape, np.nan)
    prior = TreePrior(ranges=options.prior_name == "custom")
    writer = None
    bar = progress_bar(n, options.progress)
    try:
        for lo in range(0, n, options.chunk_frames):
            frames = np.arange(lo, min(n, lo + options.chunk_frames))
            chunk = markers[frames]
            present = np.all(np.isfinite(chunk), axis=-1)
            fit = fit_tree_ls(model, chunk)
            singular = is_singular(fit.jtj)
            dof = 3 * present.sum(axis=-1) - p
            q = fit.q.copy()
            sd = fit.sd
            for i, frame in enumerate(frames):
                absent = [
                    m for m, seen in zip(model.marker_names, present[i], strict=True) if not seen
                ]
                if absent:
                    flags[frame].append(f"missing({_names(absent)})")
                if singular[i]:
                    left = undetermined_parameters(fit.jtj[i], names)
                    flags[frame].append(f"unidentifiable(params not determined: {_names(left)})")
                    q[i, [names.index(x) for x in left]] = np.nan
                elif dof[i] <= 0:
                    flags[frame].append(f"noise-undetermined({dof[i] + p} coordinates for {p})")
                if not fit.converged[i]:
                    flags[frame].append("ls-not-converged")
                if fit.minima[i]:
                    flags[frame].append("ls-local-minimum(the two starts found different minima)")
                if fit.sigma_hat_m[i] > options.misfit_sigma_m:
                    flags[frame].append(f"misfit(sigma-hat {1e3 * fit.sigma_hat_m[i]:.1f} mm)")
            predicted = tree_markers(np.where(np.isfinite(q), q, fit.q), model)
            residual[frames] = np.where(present[..., None], chunk - predicted, np.nan)
            for j, name in enumerate(names):
                columns[f"{name}_ls"][frames] = q[:, j]
                columns[f"{name}_ls_sd"][frames] = sd[:, j]
            columns["sigma_ls"][frames] = fit.sigma_hat_m
            columns["markers_present"][frames] = present.sum(axis=-1)
            _flag_gimbal(flags, frames, q, model)
            eligible = (
                ~singular
                & (dof > 0)
                & (fit.sigma_hat_m > NOISE_FREE_M)
                & (options.bayes_every > 0)
                & (frames % max(options.bayes_every, 1) == 0)
            )
            if not eligible.any():
                bar.update(len(frames))
                continue
            index = np.flatnonzero(eligible)
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                posterior = fit_tree_posterior(
                    model,
                    chunk[index],
                    prior=prior,
                    sampler=options.sampler,
                    seed=options.seed,
                    frame_ids=frames[index],
                    n_chains=options.n_chains,
                    fit=_subset(fit, index),
                ).posterior
            _record_posterior(columns, flags, frames[index], posterior, names)
            if posterior_path is not None:
                writer = writer or PosteriorWriter(posterior_path, model.marker_names, None)
                writer.append(posterior, frames[index], {"markers": chunk[index]})
            bar.update(len(frames))
    finally:
        bar.close()
    sigma = columns["sigma_ls"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        median = np.nanmedian(sigma)
    for frame in np.flatnonzero(sigma > POOR_FIT_FACTOR * median):
        flags[frame].append(f"poor-fit(sigma-hat {sigma[frame] / median:.1f} x the median)")
    status = [SEPARATOR.join(f) if f else "ok" for f in flags]
    table = pd.DataFrame({"frame": np.arange(n), "status": status, **columns})
    return table, residual, writer is not None


def _subset(fit, index):
    import dataclasses

    fields = {}
    for f in dataclasses.fields(fit):
        value = getattr(fit, f.name)
        if isinstance(value, np.ndarray) and value.ndim and len(value) == len(fit.q):
            value = value[index]
        fields[f.name] = value
    return type(fit)(**fields)


def _flag_gimbal(flags, frames, q, model: TreeModel) -> None:
    from bayesik.bayes.tree import three_angle_joints

    for middle, euler in three_angle_joints(model):
        margin = so3.lock_margin(q[:, middle], "ZXZ" if euler else "ZXY")
        for i in np.flatnonzero(margin < so3.GIMBAL_MARGIN_RAD):
            name, degrees = model.param_names[middle], np.degrees(margin[i])
            flags[frames[i]].append(f"gimbal-lock({name} {degrees:.0f} deg from lock)")


def _record_posterior(columns, flags, frames, posterior, names) -> None:
    draws = np.asarray(posterior.draws)  # (n, chains, draws, p)
    sigma = np.asarray(posterior.sigma_draws)
    low, high = draw_quantile(draws, [0.025, 0.975], axis=(1, 2))
    rhat, ess = posterior.rhat, posterior.ess_bulk
    for j, name in enumerate(names):
        columns[f"{name}_mean"][frames] = draws[..., j].mean(axis=(1, 2))
        columns[f"{name}_sd"][frames] = draws[..., j].std(axis=(1, 2), ddof=1)
        columns[f"{name}_ci_low"][frames] = low[:, j]
        columns[f"{name}_ci_high"][frames] = high[:, j]
        columns[f"{name}_rhat"][frames] = rhat[:, j]
        columns[f"{name}_ess_bulk"][frames] = ess[:, j]
    columns["sigma_mean"][frames] = sigma.mean(axis=(1, 2))
    s_low, s_high = draw_quantile(sigma, [0.025, 0.975], axis=(1, 2))
    columns["sigma_ci_low"][frames], columns["sigma_ci_high"][frames] = s_low, s_high
    for i, frame in enumerate(frames):
        slow = [n for n, r in zip(names, rhat[i], strict=False) if r > 1.01]
        if slow:
            flags[frame].append(f"bayes-not-converged(R-hat > 1.01: {_names(slow)})")
        few = [n for n, e in zip(names, ess[i], strict=False) if e < LOW_ESS]
        if few:
            flags[frame].append(f"bayes-low-ess(bulk ESS < {LOW_ESS:g}: {_names(few)})")


def write_tree_fit(
    model_path, markers_path, out_dir, options: FitOptions = DEFAULT_OPTIONS, config=None,
    overwrite: bool = False,
) -> dict:  # fmt: skip
    """Fit a ``.bioMod`` tree to a TRC/C3D file and write the files of the module doc
    into ``out_dir``, all or nothing; returns ``config.json``'s content."""
    from bayesik.bayes.tree import TreePrior
    from bayesik.io import OutputFolderError
    from bayesik.io.biomod import read_biomod, reported_coordinates
    from bayesik.io.mapping import lab_data
    from bayesik.io.marker_table import read_marker_table
    from bayesik.io.output import save_figure, staged_output, write_json_atomic
    from bayesik.recording.figure import plot_estimates
    from bayesik.recording.lab_outputs import write_storage_files
    from bayesik.recording.run import with_named_coordinates
    from bayesik.recording.write import status_counts

    start = time.perf_counter()
    out = pathlib.Path(out_dir).expanduser().absolute()
    for source in (model_path, markers_path):
        path = pathlib.Path(source).expanduser().absolute()
        if out == path or out in path.parents:
            raise OutputFolderError(
                f"output folder {out} holds an input, {source}: write the results elsewhere"
            )
    model = read_biomod(model_path)
    reported = reported_coordinates(
        pathlib.Path(model_path).read_text(encoding="utf-8"), model, str(model_path)
    )
    table_in = read_marker_table(markers_path)
    data = lab_data(table_in, model, str(model_path))
    markers = np.asarray(data.markers_m, dtype=float)
    n = len(markers)
    times = data.time if data.time is not None else np.arange(n) / (data.rate_hz or 1.0)
    with staged_output(out_dir, overwrite=overwrite) as staging:
        posterior_path = staging / "posterior.nc" if options.bayes_every else None
        fit_start = time.perf_counter()
        table, residual, sampled = fit_tree_frames(model, markers, options, posterior_path)
        fit_s = time.perf_counter() - fit_start
        table.insert(1, "time", np.asarray(times, dtype=float))
        named = [c for c in reported if (c.name, c.sign, c.zero) != (c.parameter, 1, 0.0)]
        table = with_named_coordinates(table, named, before="markers_present")
        table.to_csv(staging / "estimates.csv", index=False, float_format="%.10g")
        files = write_storage_files(
            staging, table["time"].to_numpy(), reported, model.marker_names, table, residual,
            bool(options.bayes_every) and sampled,
        )  # fmt: skip
        axes = plot_estimates(table, model.param_names, model.angle_mask)
        figure = axes[0].figure
        how = f"prior {options.prior_name}, sampler {options.sampler}" if sampled else "LS only"
        figure.suptitle(
            f"{pathlib.Path(markers_path).name}: {n} frames, {model.name}, {how}", fontsize=9
        )
        figure.tight_layout()
        save_figure(figure, staging / "estimates.png", dpi=100)
        document = dict(config or {})
        document.update(
            {
                "model_kind": "tree3d",
                "model": str(model_path),
                "param_names": list(model.param_names),
                "coordinates": [c.record() for c in reported],  # fmt: skip
                "joints": [
                    {
                        "segment": s.name,
                        "parent": s.parent,
                        "joint": s.joint,
                        "translations": s.translations,
                        "rotations": s.rotations,
                    }
                    for s in model.segments
                ],  # fmt: skip
                "units_in": table_in.units_in,
                "units_out": "m, rad (ik*.mot: deg, m)",
                "n_frames": n,
                "prior": TreePrior(ranges=options.prior_name == "custom").statement(),
                "sampler": options.sampler,
                "seed": options.seed,
                "bayes_every": options.bayes_every,
                "chunk_frames": options.chunk_frames,
                "n_chains": options.n_chains,
                "status_counts": status_counts(table["status"]),
                "misfit_sigma_m": options.misfit_sigma_m,
                "markers_file": {
                    "source": str(markers_path),
                    "labels_used": list(data.file_labels),
                    "labels_ignored": list(data.ignored_labels),
                    "rate_hz": data.rate_hz,
                },
                "files": sorted(
                    ["estimates.csv", "estimates.png", "config.json", *files]
                    + (["posterior.nc"] if sampled else [])
                ),
                "timings_s": {"fit_s": fit_s, "total_s": time.perf_counter() - start},
            }
        )
        write_json_atomic(document, staging / "config.json")
    return document
