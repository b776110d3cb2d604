"""``bayesik calibrate``: a model file from a calibration template and a static trial."""

from __future__ import annotations

import math

from bayesik.cli._common import add_overwrite, out_path


def add_command(subparsers) -> None:
    calibrate = subparsers.add_parser(
        "calibrate",
        help="a model file from a static trial: joint centres by rule, segment lengths, markers",
        description="Calibrate TEMPLATE.toml on a static trial (TRC or C3D) into MODEL.toml "
        '(a planar chain), or, for a template of kind "tree", into MODEL.bioMod (a 3D tree '
        "of segments and joints); see README, 'From a lab's files'.",
    )
    calibrate.add_argument("--template", required=True, help="TEMPLATE.toml: joints and segments")
    calibrate.add_argument("--static", required=True, help="the static trial, a .trc or .c3d")
    calibrate.add_argument(
        "--out",
        required=True,
        type=out_path,
        help="the model file to write (MODEL.toml; MODEL.bioMod for a tree)",
    )
    add_overwrite(calibrate)
    calibrate.set_defaults(run=run)


def run(args) -> int:
    from bayesik.calibration import write_calibrated_model
    from bayesik.io.model_file import read_toml

    document, _ = read_toml(args.template)
    if document.get("kind") == "tree":
        return _run_tree(args)

    calibration, model_file = write_calibrated_model(
        args.template, args.static, args.out, overwrite=args.overwrite
    )
    model = model_file.model
    print(f"{args.out}: {model.n_links} segments from {calibration.n_frames} static frames")
    for name, length, sd, spread in zip(
        model.segment_names,
        model.lengths_m,
        calibration.lengths_sd_m,
        calibration.positions_sd_m,
        strict=True,
    ):
        print(
            f"  {name}: length {length:.4f} m (sd {sd * 1e3:.2f} mm), markers' spread up to "
            f"{spread.max() * 1e3:.2f} mm"
        )
    for coordinate in model_file.coordinates:
        zero = math.degrees(coordinate.zero) if coordinate.is_angle else coordinate.zero
        unit = "deg" if coordinate.is_angle else "m"
        sign = "-" if coordinate.sign < 0 else ""
        shift = f"{'+' if zero < 0 else '-'} {abs(zero):.3f} {unit}"
        print(f"  {coordinate.name} = {sign}({coordinate.parameter} {shift})")
    return 0


def _run_tree(args) -> int:
    import numpy as np

    from bayesik.calibration_tree import write_calibrated_tree

    calibration = write_calibrated_tree(
        args.template, args.static, args.out, overwrite=args.overwrite
    )
    model = calibration.model
    print(
        f"{args.out}: {len(model.segments)} segments, {model.n_params} degrees of freedom, "
        f"from {calibration.n_frames} static frames"
    )
    spread = max(calibration.positions_sd_m.values()) * 1e3
    print(f"  markers' spread over the static frames up to {spread:.2f} mm")
    for name, misfit in calibration.joint_misfit_deg.items():
        print(f"  {name}: the joint leaves {misfit:.1f} deg of the static relative rotation")
    static = [
        f"{name} {np.degrees(v):.1f} deg" if angle else f"{name} {v:.3f} m"
        for name, v, angle in zip(
            model.param_names, calibration.static_q, model.angle_mask, strict=True
        )
    ]
    print("  static posture: " + ", ".join(static))
    return 0
