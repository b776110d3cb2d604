"""``bayesik fit``: LS-IK and B-IK on a user's own model file and marker data.

A thin layer over :func:`bayesik.io.load_recording` and
:func:`bayesik.recording.write_fit`: nothing is written unless the whole fit
succeeds.
"""

from __future__ import annotations

from bayesik.cli._common import (
    add_overwrite,
    add_quiet,
    add_seed,
    length_mm,
    non_negative_int,
    out_path,
    positive_int,
    rate_hz,
)
from bayesik.recording.options import MISFIT_SIGMA_M, PRIOR_CHOICES, RESIDUAL_CHOICES
from bayesik.units import LENGTH_UNITS


def add_command(subparsers) -> None:
    fit = subparsers.add_parser(
        "fit",
        help="fit your own recording: LS-IK and B-IK per frame, with a status per frame",
        description="Fit MODEL.toml to DATA.csv; see README, 'Fitting your own data'.",
    )
    fit.add_argument(
        "--model", required=True, help="MODEL.toml: a chain, a rotation or a 3D cluster"
    )
    fit.add_argument(
        "--markers",
        required=True,
        help="the markers: a .trc or .c3d file (a planar model then says its plane), or a "
        ".csv of <marker>_x,<marker>_y[,<marker>_z for a 3D cluster][,time]",
    )
    fit.add_argument(
        "--out", required=True, type=out_path, help="folder for the results (created if needed)"
    )
    fit.add_argument(
        "--units",
        choices=tuple(LENGTH_UNITS),
        default=None,
        help="units of a .csv (default m); a .trc or .c3d states its own",
    )
    fit.add_argument(
        "--sampler",
        default="default",
        help="B-IK sampler: default, imh, nuts or metropolis-paper (default: default)",
    )
    fit.add_argument(
        "--prior",
        choices=PRIOR_CHOICES,
        default="vague",
        help="vague (default), ls-normal (planar), or custom (the [priors] table of MODEL.toml)",
    )
    add_seed(fit, "B-IK seed")
    fit.add_argument(
        "--reference-frame",
        type=non_negative_int,
        default=None,
        metavar="K",
        help="rotation, or 3D cluster listed without positions: the 'before' frame, counted "
        "from 0 (default 0)",
    )
    fit.add_argument(
        "--bayes-every",
        type=non_negative_int,
        default=1,
        metavar="K",
        help="B-IK on every K-th frame only (default 1: all; 0: LS only)",
    )
    fit.add_argument("--ls-only", action="store_true", help="skip B-IK (same as --bayes-every 0)")
    fit.add_argument(
        "--chunk-frames",
        type=positive_int,
        default=None,
        metavar="N",
        help="frames per chunk (default 2000): bounds memory",
    )
    trajectory = fit.add_argument_group(
        "trajectory", "a chain's whole recording as one trajectory (README: 'Whole trajectories')"
    )
    trajectory.add_argument(
        "--trajectory",
        action="store_true",
        help="fit every frame at once under a smoothness prior: gaps bridged with widening "
        "intervals, and velocities with intervals (a planar chain's recording)",
    )
    trajectory.add_argument(
        "--smoothness",
        choices=("evidence", "1", "2"),
        default="evidence",
        help="the trajectory's prior: white-noise acceleration (1), jerk (2), or the one of "
        "higher evidence (default)",
    )
    trajectory.add_argument(
        "--residual",
        choices=RESIDUAL_CHOICES,
        default="independent",
        help="the trajectory's residuals: independent across frames (default), an AR(1) "
        "series per marker coordinate, independent about clusters that each move rigidly "
        "on their segment by an offset drifting smoothly (both experimental; see README), "
        "or the first two's of higher evidence",
    )
    trajectory.add_argument(
        "--noise",
        choices=("evidence", "constant", "varying"),
        default="evidence",
        help="the trajectory's noise sd: one for the recording, varying smoothly over time "
        "(log sd linear between knots 0.25 s apart; independent residuals only), or the "
        "one of higher evidence (default)",
    )
    trajectory.add_argument(
        "--draws",
        type=positive_int,
        default=1000,
        metavar="N",
        help="the trajectory's draws per chain, 4 chains (default 1000)",
    )
    trajectory.add_argument(
        "--rate-hz",
        type=rate_hz,
        default=None,
        metavar="HZ",
        help="frame rate, where the file states none (a .csv without a time column); one "
        "that contradicts the file's is refused",
    )
    fit.add_argument(
        "--misfit-mm",
        type=length_mm,
        default=MISFIT_SIGMA_M * 1e3,
        metavar="MM",
        help="flag frames whose residual sd exceeds this (default 2 mm)",
    )
    add_overwrite(fit)
    add_quiet(fit)
    fit.set_defaults(run=run)


def run(args) -> int:
    """Run ``bayesik fit``; bad input raises :class:`~bayesik.io.BadInput` (exit 2)."""
    from bayesik.io import BadInput, load_recording
    from bayesik.recording import CHUNK_FRAMES, FitOptions, prior_for, write_fit

    if str(args.model).lower().endswith(".biomod"):
        return _run_tree(args)
    recording = load_recording(args.model, args.markers, args.units, args.reference_frame)
    bayes = args.bayes_every > 0 and not args.ls_only
    if bayes:
        from bayesik.bayes.settings import SAMPLER_NAMES

        if args.sampler not in SAMPLER_NAMES:
            raise BadInput(
                f"unknown sampler {args.sampler!r}; choose one of {', '.join(SAMPLER_NAMES)}",
                argument="sampler",
            )
    options = FitOptions(
        prior=prior_for(args.prior, recording.model_file),
        sampler=args.sampler,
        seed=args.seed,
        bayes_every=args.bayes_every if bayes else 0,
        chunk_frames=args.chunk_frames or CHUNK_FRAMES,
        progress=not args.quiet,
        misfit_sigma_m=args.misfit_mm * 1e-3,
        trajectory=args.trajectory,
        smoothness=args.smoothness if args.smoothness == "evidence" else int(args.smoothness),
        n_draws=args.draws,
        residual=args.residual,
        noise=args.noise,
    )
    if args.trajectory:
        from bayesik.recording.trajectory import check_trajectory_options, frame_rate

        check_trajectory_options(recording, options)
        frame_rate(recording, args.rate_hz)
    config = {
        "command": "bayesik fit",
        "model": str(args.model),
        "markers": str(args.markers),
        "units": args.units,
        "prior_spec": recording.model_file.priors if args.prior == "custom" else None,
    }
    if args.trajectory:
        config["rate_hz_given"] = args.rate_hz
    from bayesik.io.output import folder_lock

    with folder_lock(args.out, "fit"):
        result = write_fit(
            recording, args.out, options, config, overwrite=args.overwrite, rate_hz=args.rate_hz
        )
    if not args.quiet:
        counts = result.table["status"].eq("ok").sum()
        print(
            f"{len(result.table)} frames ({counts} ok); wrote estimates.csv, estimates.png, "
            f"config.json{', posterior.nc' if result.posterior_path else ''}"
            f"{', velocities.png' if args.trajectory else ''}, the OpenSim "
            f"files (ik*.mot, *.sto) to {args.out}"
        )
        if bayes and result.posterior_path is None:
            print("note: B-IK could sample no frame (see each frame's status): no posterior.nc")
        if result.independence.get("independent") is False:
            print(f"note: {result.independence['note']}")
        for warning in result.warnings:
            print(f"warning: {warning}")
    return 0


def _run_tree(args) -> int:
    """``bayesik fit`` of a ``.bioMod`` tree (:mod:`bayesik.recording.tree`)."""
    from pathlib import Path

    from bayesik.io import BadInput
    from bayesik.io.output import folder_lock
    from bayesik.recording import CHUNK_FRAMES, FitOptions
    from bayesik.recording.tree import write_tree_fit

    refused = {
        "--trajectory": args.trajectory,
        "--reference-frame": args.reference_frame is not None,
        "--units": args.units is not None,
        "--prior ls-normal": args.prior == "ls-normal",
    }
    for option, given in refused.items():
        if given:
            raise BadInput(
                f"{option} does not apply to a 3D tree (a .bioMod model, fitted frame by frame "
                "to a .trc or .c3d file, which states its units)"
            )
    if Path(args.markers).suffix.lower() not in (".trc", ".c3d"):
        raise BadInput(
            f"{args.markers}: a 3D tree is fitted to a .trc or .c3d file", argument="markers"
        )
    bayes = args.bayes_every > 0 and not args.ls_only
    options = FitOptions(
        prior=args.prior,
        sampler=args.sampler,
        seed=args.seed,
        bayes_every=args.bayes_every if bayes else 0,
        chunk_frames=args.chunk_frames or CHUNK_FRAMES,
        progress=not args.quiet,
        misfit_sigma_m=args.misfit_mm * 1e-3,
    )
    config = {"command": "bayesik fit", "model": str(args.model), "markers": str(args.markers)}
    with folder_lock(args.out, "fit"):
        document = write_tree_fit(
            args.model, args.markers, args.out, options, config, overwrite=args.overwrite
        )
    if not args.quiet:
        ok = document["status_counts"].get("ok", 0)
        print(
            f"{document['n_frames']} frames ({ok} ok); wrote {', '.join(document['files'])} "
            f"to {args.out}"
        )
    return 0
