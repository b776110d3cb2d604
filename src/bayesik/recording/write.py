"""Write a fitted recording's files into a folder, all or nothing."""

from __future__ import annotations

import dataclasses
import pathlib
import time

import pandas as pd

from bayesik.io import Recording
from bayesik.io.output import save_figure, staged_output, write_json_atomic
from bayesik.recording.figure import plot_estimates
from bayesik.recording.options import DEFAULT_OPTIONS, FitOptions
from bayesik.recording.run import FitResult, fit_recording
from bayesik.recording.status import flag_names


def status_counts(status: pd.Series) -> dict[str, int]:
    """How many frames carry each flag (``ok`` counted as a flag of its own)."""
    counts: dict[str, int] = {}
    for value in status:
        for name in flag_names(value) or ["ok"]:
            counts[name] = counts.get(name, 0) + 1
    return dict(sorted(counts.items()))


def write_fit(recording: Recording, out_dir, options: FitOptions = DEFAULT_OPTIONS, config=None):
    """Fit ``recording`` and write its outputs into ``out_dir``, all or nothing.

    Writes ``estimates.csv``, ``posterior.nc`` (unless LS only),
    ``estimates.png`` and ``config.json`` (``config`` plus what was run).

    Returns
    -------
    FitResult
    """
    start = time.perf_counter()
    with staged_output(out_dir) as staging:
        posterior_path = staging / "posterior.nc" if options.bayes_every else None
        result = fit_recording(recording, options, posterior_path)
        result.table.to_csv(staging / "estimates.csv", index=False, float_format="%.10g")
        model = recording.model
        axes = plot_estimates(result.table, model.param_names, model.angle_mask)
        figure = axes[0].figure
        figure.suptitle(
            f"{pathlib.Path(recording.data.source).name}: {len(result.table)} frames, "
            + (
                f"prior {options.prior_name}, sampler {options.sampler}"
                if options.bayes_every
                else "LS only"
            ),
            fontsize=9,
        )
        figure.tight_layout()
        save_figure(figure, staging / "estimates.png", dpi=120)
        result.timings_s["total_s"] = time.perf_counter() - start
        document = dict(config or {})
        document.update(
            {
                "model_kind": model.kind,
                "param_names": list(model.param_names),
                "units_in": recording.units,
                "units_out": "m, rad",
                "reference_frame": recording.reference_frame,
                "marker_spacing_ratio": recording.spacing_ratio,
                "n_frames": recording.n_frames,
                "prior": options.prior_name,
                "sampler": options.sampler,
                "seed": options.seed,
                "bayes_every": options.bayes_every,
                "chunk_frames": options.chunk_frames,
                "n_chains": options.n_chains,
                "status_counts": status_counts(result.table["status"]),
                "timings_s": result.timings_s,
            }
        )
        write_json_atomic(document, staging / "config.json")
    if result.posterior_path is not None:
        out = pathlib.Path(out_dir).expanduser().absolute()
        result = dataclasses.replace(result, posterior_path=out / "posterior.nc")
    return result


__all__ = ["FitResult", "status_counts", "write_fit"]
