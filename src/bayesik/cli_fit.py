"""``bayesik fit``: LS-IK and B-IK on a user's own model file and marker data.

A thin layer over :func:`bayesik.io.load_recording` and
:func:`bayesik.fitting.write_fit`: every bad input becomes a one-line message
and exit code 2 (through the CLI's ``UsageError``), and nothing is written
unless the whole fit succeeds.
"""

from __future__ import annotations

import argparse

PRIOR_CHOICES = ("vague", "ls-normal", "custom")
"""Priors usable on real data (the others need the truth)."""


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def add_fit_command(subparsers) -> argparse.ArgumentParser:
    """Add the ``fit`` subcommand to the ``bayesik`` parser's ``subparsers``."""
    from bayesik.cli import _positive_int

    fit = subparsers.add_parser(
        "fit",
        help="fit your own recording: LS-IK and B-IK per frame, with a status per frame",
        description="Fit MODEL.toml to DATA.csv; see README, 'Fitting your own data'.",
    )
    fit.add_argument("--model", required=True, help="MODEL.toml: a chain or a rotation")
    fit.add_argument("--markers", required=True, help="DATA.csv: <marker>_x,<marker>_y[,time]")
    fit.add_argument("--out", required=True, help="folder for the results (created if needed)")
    fit.add_argument("--units", choices=("m", "mm"), default="m", help="units of DATA.csv")
    fit.add_argument(
        "--sampler",
        default="default",
        help="B-IK sampler: default, imh, nuts or metropolis-paper (default: default)",
    )
    fit.add_argument(
        "--prior",
        choices=PRIOR_CHOICES,
        default="vague",
        help="vague (default), ls-normal, or custom (the [priors] table of MODEL.toml)",
    )
    fit.add_argument("--seed", type=int, default=0, help="B-IK seed (default 0)")
    fit.add_argument(
        "--reference-frame",
        type=_non_negative_int,
        default=None,
        metavar="K",
        help="rotation only: the 'before' frame, counted from 0 (default 0)",
    )
    fit.add_argument(
        "--bayes-every",
        type=_non_negative_int,
        default=1,
        metavar="K",
        help="B-IK on every K-th frame only (default 1: all; 0: LS only)",
    )
    fit.add_argument("--ls-only", action="store_true", help="skip B-IK (same as --bayes-every 0)")
    fit.add_argument(
        "--chunk-frames",
        type=_positive_int,
        default=None,
        metavar="N",
        help="frames per chunk (default 2000): bounds memory",
    )
    fit.add_argument("--quiet", action="store_true", help="no progress bar")
    fit.set_defaults(run=run_fit)
    return fit


def _prior(name: str, model_file):
    """The prior object for ``--prior name``; ``custom`` comes from MODEL.toml's [priors]."""
    if name != "custom":
        return name
    from bayesik.bayes import Custom, Normal, StudentT, Uniform
    from bayesik.io import BadInput

    if not model_file.priors:
        raise BadInput(f"--prior custom: {model_file.source} has no [priors] table")
    families = {"uniform": Uniform, "normal": Normal, "student_t": StudentT}
    params = {
        name: families[family](*values)
        for name, (family, *values) in model_file.priors.items()
        if name != "sigma"
    }
    sigma = model_file.priors.get("sigma")
    return Custom(params, sigma_range_m=None if sigma is None else tuple(sigma[1:]))


def run_fit(args) -> int:
    """Run ``bayesik fit``; bad input raises the CLI's ``UsageError`` (exit 2)."""
    from bayesik.cli import UsageError
    from bayesik.fitting import CHUNK_FRAMES, FitOptions, write_fit
    from bayesik.io import BadInput, load_recording

    try:
        recording = load_recording(args.model, args.markers, args.units, args.reference_frame)
        bayes = args.bayes_every > 0 and not args.ls_only
        if bayes:
            from bayesik.bayes import SAMPLER_NAMES

            if args.sampler not in SAMPLER_NAMES:
                raise BadInput(
                    f"--sampler {args.sampler!r}: choose one of {', '.join(SAMPLER_NAMES)}"
                )
        options = FitOptions(
            prior=_prior(args.prior, recording.model),
            sampler=args.sampler,
            seed=args.seed,
            bayes_every=args.bayes_every if bayes else 0,
            chunk_frames=args.chunk_frames or CHUNK_FRAMES,
            progress=not args.quiet,
        )
        config = {
            "command": "bayesik fit",
            "model": str(args.model),
            "markers": str(args.markers),
            "units": args.units,
            "prior_spec": recording.model.priors if args.prior == "custom" else None,
        }
        result = write_fit(recording, args.out, options, config)
    except BadInput as problem:
        raise UsageError(f"bayesik fit: {problem}") from None
    if not args.quiet:
        counts = result.table["status"].eq("ok").sum()
        print(
            f"{len(result.table)} frames ({counts} ok); wrote estimates.csv, estimates.png, "
            f"config.json{', posterior.nc' if result.posterior_path else ''} to {args.out}"
        )
    return 0
