"""3D kinematic trees: the model, its kinematics, the .bioMod files, and LS IK."""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import least_squares

from bayesik.bayes.quantiles import draw_quantile
from bayesik.bayes.tree import TreePrior, fit_tree_posterior, haar_log_density
from bayesik.io.biomod import BioModError, biomod_text, parse_biomod
from bayesik.kinematics import so3
from bayesik.kinematics.tree import (
    Segment,
    TreeModel,
    canonical,
    tree_jacobian,
    tree_markers,
)
from bayesik.ls.tree import _cholesky_solve, fit_tree_ls
from bayesik.models import lower_limb

pytestmark = pytest.mark.jax_programs("tree-ls")

LIMB = lower_limb()


def random_poses(n, seed, spread=0.3):
    rng = np.random.default_rng(seed)
    q = rng.normal(0.0, spread, (n, LIMB.n_params))
    q[:, :3] = rng.normal(0.0, 0.5, (n, 3))
    return canonical(q, LIMB), rng


def angle_error(a, b, model=LIMB):
    d = np.abs(a - b)
    return np.where(model.angle_mask, np.minimum(d, 2 * np.pi - d), d)


# -- the model ----------------------------------------------------------------


def test_segment_refuses_what_its_joint_cannot_have():
    with pytest.raises(ValueError, match="unknown joint"):
        Segment("a", None, "socket")
    with pytest.raises(ValueError, match="1 rotation"):
        Segment("a", None, "hinge", "ZX")
    with pytest.raises(ValueError, match="two equal axes"):
        Segment("a", None, "ball", "ZZX")
    with pytest.raises(ValueError, match="not a rotation"):
        Segment("a", None, "weld", offset_rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="declared before"):
        TreeModel((Segment("b", "a", "hinge"), Segment("a", None, "free")))
    with pytest.raises(ValueError, match="low < high"):
        Segment("a", None, "hinge", ranges=((1.0, -1.0),))


def test_coordinates_in_biorbd_order():
    assert LIMB.n_params == 12 and LIMB.n_markers == 14
    assert LIMB.param_names[:3] == ("pelvis_tx", "pelvis_ty", "pelvis_tz")
    assert LIMB.angle_mask.tolist() == [False] * 3 + [True] * 9
    # a pelvis coordinate moves every marker, the knee only the shank's and foot's
    assert LIMB.moves[:, 0].all()
    knee = LIMB.param_names.index("knee_flexion")
    moved = {LIMB.marker_names[k] for k in np.flatnonzero(LIMB.moves[:, knee])}
    assert moved == {"SHK1", "SHK2", "SHK3", "HEEL", "TOE", "MT5"}


def test_hinge_and_ball_kinematics_by_hand():
    tree = TreeModel(
        (
            Segment("a", None, "ball", "ZXY", markers=(("p", (0.0, -0.4, 0.0)),)),
            Segment(
                "b", "a", "hinge", "Z", offset_m=(0.0, -0.4, 0.0), markers=(("t", (0.3, 0.0, 0.0)),)
            ),
        )
    )
    q = np.array([0.3, -0.2, 0.5, 0.7])
    turn = so3.matrix_from_euler(q[:3], "ZXY")
    expected_p = turn @ [0.0, -0.4, 0.0]
    knee = turn @ [0.0, -0.4, 0.0]
    expected_t = knee + turn @ so3.axis_rotation(2, 0.7) @ [0.3, 0.0, 0.0]
    np.testing.assert_allclose(tree_markers(q, tree), [expected_p, expected_t], atol=1e-15)


def test_jacobian_is_the_derivative():
    q, _ = random_poses(4, 0, spread=1.0)
    with jax.enable_x64(True):
        numeric = jax.vmap(jax.jacfwd(lambda x: tree_markers(x, LIMB, xp=jnp)))(jnp.asarray(q))
    np.testing.assert_allclose(tree_jacobian(q, LIMB), np.asarray(numeric), atol=1e-13)


def test_canonical_keeps_the_markers():
    q, _ = random_poses(50, 1, spread=2.0)
    q[:, 6:9] += np.pi  # off the branch
    c = canonical(q, LIMB)
    np.testing.assert_allclose(tree_markers(c, LIMB), tree_markers(q, LIMB), atol=1e-13)
    assert np.all(np.abs(c[:, 7]) <= np.pi / 2)
    np.testing.assert_array_equal(canonical(c, LIMB)[:, 3:], c[:, 3:])


# -- .bioMod ------------------------------------------------------------------


def test_biomod_round_trip():
    back = parse_biomod(biomod_text(LIMB))
    assert back.param_names == LIMB.param_names  # from the names comment
    assert back.marker_names == LIMB.marker_names and back.n_params == LIMB.n_params
    q, _ = random_poses(5, 2)
    np.testing.assert_allclose(tree_markers(q, back), tree_markers(q, LIMB), atol=1e-15)


BIOMOD = """version 4
// a thigh and a shank
segment thigh
    RT 0.1 0.2 0.3 xyz 0.05 -0.1 0.0
    translations xyz
    rotations zxy
    mass 7.5
endsegment
segment shank
    parent thigh
    rotations z
    rangesQ -2.5 0.1
endsegment
marker k1
    parent shank
    position 0.1 -0.2 0
endmarker
"""


def test_biomod_reads_rt_angles_and_ranges():
    tree = parse_biomod(BIOMOD, "leg.bioMod")
    assert [s.joint for s in tree.segments] == ["free", "hinge"]
    np.testing.assert_allclose(tree.ranges()[-1], [-2.5, 0.1])
    np.testing.assert_allclose(
        np.array(tree.segments[0].offset_rotation),
        so3.matrix_from_euler(np.array([0.1, 0.2, 0.3]), "XYZ"),
    )
    assert tree.name == "leg"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("rotations zxy", "rotations zx"), "no bayesik joint"),
        (("mass 7.5", "mass $m"), "variables"),
        (("marker k1\n    parent shank", "marker k1\n    parent foot"), "unknown segment"),
        (("endmarker\n", ""), "ends inside"),
    ],
)
def test_biomod_errors_name_the_problem(change, message):
    with pytest.raises(BioModError, match=message):
        parse_biomod(BIOMOD.replace(*change), "leg.bioMod")


# -- LS -----------------------------------------------------------------------


def test_cholesky_solve_matches_numpy():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(7, 40, 12))
    a = np.einsum("bmi,bmj->bij", a, a) + 1e-3 * np.eye(12)
    b = rng.normal(size=(7, 12))
    with jax.enable_x64(True):
        x = np.asarray(jax.jit(_cholesky_solve)(a, b))
    np.testing.assert_allclose(x, np.linalg.solve(a, b[..., None])[..., 0], rtol=1e-10, atol=1e-12)


def test_ls_recovers_noise_free_poses():
    q, _ = random_poses(300, 4)
    fit = fit_tree_ls(LIMB, tree_markers(q, LIMB))
    assert fit.converged.all()
    assert angle_error(fit.q, q).max() < 1e-9
    assert fit.rss.max() < 1e-20


def test_ls_is_the_least_squares_optimum_scipy_finds():
    """Against SciPy's least_squares, tight tolerances, started at the truth."""
    q, rng = random_poses(12, 5)
    markers = tree_markers(q, LIMB) + rng.normal(0.0, 0.002, (12, LIMB.n_markers, 3))
    fit = fit_tree_ls(LIMB, markers)
    for i in range(12):
        solution = least_squares(
            lambda x, i=i: (tree_markers(x, LIMB) - markers[i]).ravel(),
            q[i],
            jac=lambda x: tree_jacobian(x, LIMB).reshape(-1, LIMB.n_params),
            method="lm",
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
        )
        assert angle_error(canonical(solution.x, LIMB), fit.q[i]).max() < 1e-7
        assert fit.rss[i] <= 2 * solution.cost * (1 + 1e-10)


def test_sigma_hat_and_laplace_sd_are_calibrated():
    """Over 400 noise draws of one pose: sigma-hat averages sigma, and the Laplace
    sd is the spread of the estimates."""
    q, rng = random_poses(1, 6)
    sigma = 0.002
    markers = tree_markers(q, LIMB) + rng.normal(0.0, sigma, (400, LIMB.n_markers, 3))
    fit = fit_tree_ls(LIMB, markers)
    assert abs(np.mean(fit.sigma_hat_m**2) / sigma**2 - 1) < 0.03  # sd of the mean: 0.9%
    spread = np.std(fit.q, axis=0)
    laplace = np.sqrt(np.median(np.diagonal(fit.cov, axis1=1, axis2=2), axis=0))
    # the sd of a sample sd over 400 draws is 3.5%
    np.testing.assert_allclose(spread / laplace, 1.0, atol=0.15)


def test_a_frame_does_not_depend_on_its_batch():
    q, rng = random_poses(700, 7)
    markers = tree_markers(q, LIMB) + rng.normal(0.0, 0.002, (700, LIMB.n_markers, 3))
    whole = fit_tree_ls(LIMB, markers)
    part = fit_tree_ls(LIMB, markers[600:610])
    np.testing.assert_array_equal(part.q, whole.q[600:610])
    np.testing.assert_array_equal(part.cov, whole.cov[600:610])


def test_missing_markers_and_weights():
    q, rng = random_poses(20, 8)
    markers = tree_markers(q, LIMB) + rng.normal(0.0, 0.002, (20, LIMB.n_markers, 3))
    foot = [LIMB.marker_names.index(n) for n in ("HEEL", "TOE", "MT5")]
    hidden = markers.copy()
    hidden[:, foot] = np.nan
    fit = fit_tree_ls(LIMB, hidden)
    ankle = [LIMB.param_names.index(n) for n in ("ankle_dorsiflexion", "ankle_inversion")]
    assert np.isnan(fit.cov).all()  # the foot is not fixed: no Laplace covariance
    assert np.isfinite(fit.sigma_hat_m).all() and (fit.n_present == 11).all()
    rest = [k for k in range(LIMB.n_params) if k not in ankle]
    # a weight of zero is a missing marker
    weights = np.ones(LIMB.n_markers)
    weights[foot] = 0.0
    weighted = fit_tree_ls(LIMB, markers, weights)
    # (from other starts: the foot's cluster seen or not; equal to the solver's
    # precision, RSS_DECREASE: about 1e-8 rad)
    np.testing.assert_allclose(weighted.q[:, rest], fit.q[:, rest], atol=1e-7)
    np.testing.assert_allclose(weighted.rss, fit.rss, rtol=1e-9)
    # doubling every weight doubles the RSS and leaves the pose
    double = fit_tree_ls(LIMB, markers, 2.0)
    plain = fit_tree_ls(LIMB, markers)
    np.testing.assert_allclose(double.q, plain.q, atol=1e-7)
    np.testing.assert_allclose(double.rss, 2 * plain.rss, rtol=1e-9)
    with pytest.raises(ValueError, match="non-negative"):
        fit_tree_ls(LIMB, markers, -weights)


def test_two_starts_find_the_better_minimum():
    """The neutral start alone lands in worse local minima on wide poses; both
    starts keep the better fit and say where they disagreed; the cluster start
    alone (the default on complete clusters) never did worse than both."""
    q, rng = random_poses(300, 9, spread=1.2)
    markers = tree_markers(q, LIMB) + rng.normal(0.0, 0.002, (300, LIMB.n_markers, 3))
    both = fit_tree_ls(LIMB, markers, starts=("cluster", "neutral"))
    neutral = fit_tree_ls(LIMB, markers, starts=("neutral",))
    default = fit_tree_ls(LIMB, markers)
    np.testing.assert_allclose(default.rss, both.rss, rtol=1e-9)
    assert (default.start == 0).all() and not default.minima.any()
    worse = neutral.rss > both.rss * (1 + 1e-6)
    assert worse.sum() >= 5
    assert both.minima[worse].all()
    assert np.all(both.rss <= neutral.rss * (1 + 1e-9))
    # (angles near gimbal lock are ill-defined: compare the markers)
    error = np.linalg.norm(tree_markers(both.q, LIMB) - tree_markers(q, LIMB), axis=-1)
    assert error[worse].max() < 0.01


def test_bounded_fit_rests_on_the_range():
    segments = list(LIMB.segments)
    knee = segments[2]
    segments[2] = Segment(
        knee.name,
        knee.parent,
        knee.joint,
        knee.rotations,
        offset_m=knee.offset_m,
        markers=knee.markers,
        coordinates=knee.coordinates,
        ranges=((-2.5, -0.2),),
    )
    bounded = TreeModel(tuple(segments))
    q, rng = random_poses(6, 10)
    q[:, 9] = np.array([-1.0, -0.5, 0.0, 0.1, -0.3, 0.05])  # three outside the range
    markers = tree_markers(q, bounded) + rng.normal(0.0, 0.001, (6, bounded.n_markers, 3))
    fit = fit_tree_ls(bounded, markers, bounded=True)
    assert fit.on_bound[:, 9].tolist() == [False, False, True, True, False, True]
    assert np.all(fit.q[:, 9] <= -0.2 + 1e-9)
    assert np.all(fit.cov[fit.on_bound[:, 9], 9, 9] == 0.0)
    free = fit_tree_ls(bounded, markers)
    assert np.all(fit.rss >= free.rss * (1 - 1e-12))


def test_markers_must_match_the_model():
    with pytest.raises(ValueError, match="n_frames, 14, 3"):
        fit_tree_ls(LIMB, np.zeros((3, 13, 3)))
    with pytest.raises(ValueError, match="starts"):
        fit_tree_ls(LIMB, np.zeros((3, 14, 3)), starts=("previous",))


def test_a_segment_without_its_cluster_gets_the_neutral_start_too():
    q, rng = random_poses(8, 18)
    markers = tree_markers(q, LIMB) + rng.normal(0.0, 0.002, (8, LIMB.n_markers, 3))
    thigh = [LIMB.marker_names.index(n) for n in ("THI1", "THI2")]
    markers[:4, thigh] = np.nan  # two of four left: the thigh's cluster fixes nothing
    fit = fit_tree_ls(LIMB, markers)
    both = fit_tree_ls(LIMB, markers, starts=("cluster", "neutral"))
    np.testing.assert_array_equal(fit.q[:4], both.q[:4])
    np.testing.assert_array_equal(fit.n_iter[:4], both.n_iter[:4])
    assert (fit.n_iter[4:] < both.n_iter[4:]).all()  # one start there
    assert (angle_error(fit.q, q) < 5 * fit.sd).all()


# -- biorbd -------------------------------------------------------------------


def gait_like(n, seed):
    """A smooth trajectory of the limb (frames close to each other, as biorbd's
    warm-started IK expects)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)[:, None]
    amplitude = rng.uniform(0.1, 0.5, LIMB.n_params)
    phase = rng.uniform(0, 2 * np.pi, LIMB.n_params)
    q = amplitude * np.sin(2 * np.pi * t + phase)
    q[:, 1] += 0.9
    return q, rng


def test_markers_and_ls_equal_biorbds(tmp_path):
    biorbd = pytest.importorskip("biorbd")
    from bayesik.bench_tree import biorbd_model

    model = biorbd_model(LIMB)
    assert model.nbQ() == LIMB.n_params
    q, rng = gait_like(30, 11)
    theirs = np.array([[m.to_array() for m in model.markers(row)] for row in q])
    np.testing.assert_allclose(tree_markers(q, LIMB), theirs, atol=1e-14)
    markers = tree_markers(q, LIMB) + rng.normal(0.0, 0.002, q.shape[:1] + (LIMB.n_markers, 3))
    ours = fit_tree_ls(LIMB, markers)
    ik = biorbd.InverseKinematics(model, np.transpose(markers, (2, 1, 0)))
    solution = canonical(ik.solve("only_lm").T, LIMB)
    # biorbd stops at scipy's xtol=1e-6 (relative): within a few 1e-6 rad of the
    # optimum; refined on biorbd's own markers and Jacobian, it is ours to 1e-7
    assert angle_error(solution, ours.q).max() < 2e-5
    for i in range(0, 30, 6):

        def residual(x, i=i):
            return (np.array([m.to_array() for m in model.markers(x)]) - markers[i]).ravel()

        def jacobian(x):
            return np.vstack([j.to_array() for j in model.markersJacobian(x)])

        refined = least_squares(
            residual, solution[i], jac=jacobian, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15
        )
        assert angle_error(canonical(refined.x, LIMB), ours.q[i]).max() < 1e-7


# -- B-IK ---------------------------------------------------------------------


def standing_poses(n, seed):
    """Gait-like poses (joint angles within about 30 deg of standing)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(0.0, 0.25, (n, LIMB.n_params))
    q[:, 1] += 0.9
    return canonical(q, LIMB), rng


@pytest.mark.slow
def test_posterior_covers_and_converges():
    """64 frames at 2 mm: the default sampler's diagnostics pass in nearly every
    frame and the 95% intervals cover the truth at the nominal rate, pooled over
    coordinates (768 intervals: 95% +- 2.4% at 3 sd)."""
    q, rng = standing_poses(64, 12)
    markers = tree_markers(q, LIMB) + rng.normal(0.0, 0.002, (64, LIMB.n_markers, 3))
    posterior = fit_tree_posterior(LIMB, markers)
    assert posterior.draws.shape == (64, 4, 500, LIMB.n_params)
    assert np.mean(posterior.rhat.max(axis=1) <= 1.01) >= 0.95
    low, high = draw_quantile(posterior.draws, [0.025, 0.975], axis=(1, 2))
    inside = (q >= low) & (q <= high)
    assert abs(inside.mean() - 0.95) < 0.025
    # sigma: its posterior median near the truth
    assert abs(np.median(posterior.sigma_draws) / 0.002 - 1) < 0.05
    # a frame's draws do not depend on its batch
    again = fit_tree_posterior(LIMB, markers[40:43], frame_ids=np.arange(40, 43))
    np.testing.assert_array_equal(again.draws, posterior.draws[40:43])


def test_haar_factor_and_the_middle_angle_box():
    u = np.zeros((LIMB.n_params, 3))
    u[4] = [0.0, 0.5, -1.2]  # pelvis_list, the middle of the pelvis's ZXY
    u[7] = [0.3, 0.0, 1.0]  # hip_adduction
    expected = np.log(np.cos(u[4])) + np.log(np.cos(u[7]))
    with jax.enable_x64(True):
        np.testing.assert_allclose(np.asarray(haar_log_density(jnp.asarray(u), LIMB)), expected)
    q, rng = standing_poses(3, 13)
    fit = fit_tree_ls(LIMB, tree_markers(q, LIMB) + rng.normal(0, 0.002, (3, LIMB.n_markers, 3)))
    rows = TreePrior().arrays(LIMB, fit)
    np.testing.assert_allclose(rows.a[:, [4, 7]], -np.pi / 2)
    np.testing.assert_allclose(rows.b[:, [4, 7]], np.pi / 2)
    knee = LIMB.param_names.index("knee_flexion")
    np.testing.assert_allclose(rows.b[:, knee] - rows.a[:, knee], 2 * np.pi)
    with pytest.raises(ValueError, match="unknown ball"):
        TreePrior(ball="quaternion")


@pytest.mark.slow
def test_the_limb_bench_times_ls_bayes_and_biorbd(tmp_path, capsys):
    import pandas as pd

    from bayesik.cli import main

    argv = ["bench", "--model", "limb3d", "--n", "20", "--repeats", "1", "--subset", "10"]
    assert main([*argv, "--out", str(tmp_path / "b"), "--quiet"]) == 0
    table = pd.read_csv(tmp_path / "b" / "bench.csv")
    methods = ["ls", "ls-both-starts", "bayes"]
    for package in ("biorbd", "opensim"):
        try:
            __import__(package)
            methods.append(f"{package}-ik")
        except ImportError:
            pass
    assert table["method"].tolist() == methods
    assert (table["per_frame_ms"] > 0).all() and table.loc[0, "ratio_to_ls"] == 1.0
    assert 0.0 <= table.loc[2, "share_ok"] <= 1.0
    peers = table[table["method"].str.endswith("-ik")]
    assert (peers["same_minimum"] > 0.5).all() and (peers["max_dq_rad"] < 1e-3).all()
    assert "12-DoF lower limb" in capsys.readouterr().out


@pytest.mark.slow
def test_fit_a_biomod_to_a_trc_end_to_end(tmp_path, capsys):
    """bayesik fit on a .bioMod and a TRC: every file, the .mot in the model's order
    (deg), a hidden foot flagged and its coordinates left undetermined."""
    import json

    import pandas as pd

    from bayesik.cli import main
    from bayesik.io.biomod import write_biomod
    from bayesik.io.opensim import read_storage
    from bayesik.io.trc import write_trc

    q, rng = gait_like(40, 14)
    markers = tree_markers(q, LIMB) + rng.normal(0.0, 0.001, (40, LIMB.n_markers, 3))
    foot = [LIMB.marker_names.index(n) for n in ("HEEL", "TOE", "MT5")]
    markers[10:14, foot] = np.nan
    write_biomod(LIMB, tmp_path / "limb.bioMod")
    write_trc(tmp_path / "walk.trc", LIMB.marker_names, markers, 100.0)
    argv = ["fit", "--model", str(tmp_path / "limb.bioMod"), "--markers"]
    argv += [str(tmp_path / "walk.trc"), "--out", str(tmp_path / "out")]
    assert main(argv) == 0
    out = tmp_path / "out"
    expected = "config.json estimates.csv estimates.png ik.mot ik_ls.mot ik_marker_errors.sto"
    expected += " ik_sd.sto marker_residuals.csv posterior.nc"
    assert sorted(p.name for p in out.iterdir()) == expected.split()
    header, motion = read_storage(out / "ik.mot")
    assert header["inDegrees"] == "yes"
    assert list(motion.columns) == ["time", *LIMB.param_names]
    knee = LIMB.param_names.index("knee_flexion")
    ok = ~np.isin(np.arange(40), np.arange(10, 14))
    np.testing.assert_allclose(motion["knee_flexion"][ok], np.degrees(q[ok, knee]), atol=2.0)
    table = pd.read_csv(out / "estimates.csv")
    assert table["status"][10].startswith("missing(HEEL, TOE, MT5); unidentifiable(")
    assert np.isnan(table["ankle_inversion_ls"][10:14]).all()
    assert np.isfinite(table["knee_flexion_ls"][10:14]).all()
    assert np.isfinite(table["knee_flexion_mean"][ok]).all()
    config = json.loads((out / "config.json").read_text())
    assert config["model_kind"] == "tree3d" and config["param_names"] == list(LIMB.param_names)
    assert "40 frames" in capsys.readouterr().out
    assert main([*argv[:-1], str(tmp_path / "again"), "--trajectory"]) == 2
    assert "does not apply to a 3D tree" in capsys.readouterr().err


# -- calibration from a static trial ------------------------------------------

OPENSIM = pathlib.Path(__file__).parent / "data" / "opensim-core"
TEMPLATE = pathlib.Path(__file__).parents[1] / "examples" / "lab" / "lower_limb_template.toml"


def test_anatomical_frames_are_right_handed_rotations():
    from bayesik.calibration_tree import anatomical_frame

    rng = np.random.default_rng(15)
    primary, secondary = rng.normal(size=(2, 50, 3))
    for a, b in [("y", "z"), ("z", "x"), ("x", "z"), ("z", "y")]:
        frame = anatomical_frame(None, primary, secondary, a, b)
        np.testing.assert_allclose(
            frame @ np.swapaxes(frame, -1, -2), np.broadcast_to(np.eye(3), frame.shape), atol=1e-12
        )
        np.testing.assert_allclose(np.linalg.det(frame), 1.0)
        column = frame[..., "xyz".index(a)]
        np.testing.assert_allclose(
            column, primary / np.linalg.norm(primary, axis=-1, keepdims=True)
        )


def test_calibrate_a_tree_on_the_real_static_trial(tmp_path, capsys):
    """subject01's static trial: a .bioMod whose LS fit of the static frames has a
    residual sd near the markers' spread, the hip (a ball) with no misfit, and the
    knee reported with its sign and static zero in the walk's fitted files."""
    import pandas as pd

    from bayesik.cli import main
    from bayesik.io.biomod import read_biomod
    from bayesik.io.mapping import lab_data
    from bayesik.io.marker_table import read_marker_table

    out = tmp_path / "limb.bioMod"
    static = OPENSIM / "subject01_static.trc"
    argv = ["calibrate", "--template", str(TEMPLATE), "--static", str(static), "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "12 degrees of freedom, from 300 static frames" in text
    assert "thigh: the joint leaves 0.0 deg" in text
    model = read_biomod(out)
    assert model.param_names[6:] == (
        "hip_flexion", "hip_adduction", "hip_rotation", "knee_flexion",
        "ankle_dorsiflexion", "ankle_inversion",
    )  # fmt: skip
    np.testing.assert_allclose(model.ranges()[9], np.radians([-150.0, 10.0]))
    markers = lab_data(read_marker_table(static), model).markers_m[::30]
    fit = fit_tree_ls(model, markers)
    # a hinge knee and a universal ankle cannot place every marker exactly
    assert np.all(fit.sigma_hat_m < 0.004)
    knee = model.param_names.index("knee_flexion")
    assert np.all(np.abs(np.degrees(fit.q[:, knee])) < 10.0)  # standing
    assert main(argv) == 2  # exists
    # the knee reported as flexion from the static posture, in the fit's outputs
    from bayesik.io.biomod import reported_coordinates
    from bayesik.io.opensim import read_storage

    reported = reported_coordinates(out.read_text(), model)
    knee_angle = reported[knee]
    assert (knee_angle.name, knee_angle.sign) == ("knee_angle", -1)
    assert abs(knee_angle.zero - np.mean(fit.q[:, knee])) < np.radians(1.0)
    walk = OPENSIM / "subject01_walk1.trc"
    fitted = tmp_path / "fit"
    argv = ["fit", "--model", str(out), "--markers", str(walk), "--out", str(fitted), "--ls-only"]
    assert main([*argv, "--quiet"]) == 0
    _, motion = read_storage(fitted / "ik_ls.mot")
    assert list(motion.columns)[10] == "knee_angle"
    table = pd.read_csv(fitted / "estimates.csv")
    expected = -np.degrees(table["knee_flexion_ls"] - knee_angle.zero)
    np.testing.assert_allclose(motion["knee_angle"], expected, atol=1e-9)
    np.testing.assert_allclose(table["knee_angle_deg_ls"], expected, atol=1e-9)
    assert motion["knee_angle"].max() > 50.0  # swing: the knee bends


# -- OpenSim ------------------------------------------------------------------


def test_opensim_markers_and_ik_equal_ours(tmp_path):
    pytest.importorskip("opensim")
    from bayesik.io.osim import opensim_ik, opensim_markers, write_osim

    # a turned joint frame (RT angles) and a slider too
    tree = parse_biomod(BIOMOD, "leg.bioMod")
    q = np.array([[0.1, 0.8, -0.2, 0.3, -0.2, 0.4, -0.7]])
    np.testing.assert_allclose(opensim_markers(tree, q), tree_markers(q, tree), atol=1e-14)
    q, rng = gait_like(25, 16)
    np.testing.assert_allclose(opensim_markers(LIMB, q[:3]), tree_markers(q[:3], LIMB), atol=1e-14)
    markers = tree_markers(q, LIMB) + rng.normal(0.0, 0.002, q.shape[:1] + (LIMB.n_markers, 3))
    theirs = canonical(opensim_ik(LIMB, markers, accuracy=1e-10), LIMB)
    ours = fit_tree_ls(LIMB, markers)
    assert angle_error(theirs, ours.q).max() < 1e-7
    assert write_osim(LIMB, tmp_path / "limb.osim").stat().st_size > 0


def test_peers_agree_on_the_real_walk(tmp_path):
    """subject01's walk (30 frames) on its calibrated tree: biorbd's IK and OpenSim's
    (accuracy 1e-10) reach bayesik's LS minimum, to their tolerances."""
    if not any(_installed(p) for p in ("biorbd", "opensim")):
        pytest.skip("neither biorbd nor opensim is installed")
    from bayesik.bench_tree import _agreement, _biorbd_ik
    from bayesik.calibration_tree import write_calibrated_tree
    from bayesik.io.biomod import read_biomod
    from bayesik.io.mapping import lab_data
    from bayesik.io.marker_table import read_marker_table

    path = tmp_path / "limb.bioMod"
    write_calibrated_tree(TEMPLATE, OPENSIM / "subject01_static.trc", path)
    model = read_biomod(path)
    markers = lab_data(read_marker_table(OPENSIM / "subject01_walk1.trc"), model).markers_m[:30]
    ours = fit_tree_ls(model, markers)
    if _installed("biorbd"):
        found = _agreement(model, _biorbd_ik(model, markers)[0], markers, ours.q, ours.rss)
        assert found["same_minimum"] == 1.0 and found["max_dq_rad"] < 2e-5
    if _installed("opensim"):
        from bayesik.io.osim import opensim_ik

        theirs = opensim_ik(model, markers, 60.0, accuracy=1e-10)
        found = _agreement(model, theirs, markers, ours.q, ours.rss)
        assert found["same_minimum"] == 1.0 and found["max_dq_rad"] < 1e-7


def _installed(package: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(package) is not None


def test_a_branching_tree_two_legs_from_one_pelvis():
    """Children share a parent: the Jacobian is still the derivative, and LS
    recovers noise-free poses of both legs."""
    pelvis, thigh, shank, foot = LIMB.segments
    left = [
        Segment(
            f"{s.name}_l", f"{s.parent}_l" if s.parent != "pelvis" else "pelvis", s.joint,
            s.rotations, offset_m=(s.offset_m[0], s.offset_m[1], -s.offset_m[2]),
            markers=tuple((f"{n}_l", (x, y, -z)) for n, (x, y, z) in s.markers),
        )
        for s in (thigh, shank, foot)
    ]  # fmt: skip
    tree = TreeModel((pelvis, thigh, shank, foot, *left))
    assert tree.n_params == 18 and tree.parent_index.tolist() == [-1, 0, 1, 2, 0, 4, 5]
    rng = np.random.default_rng(19)
    q = rng.normal(0.0, 0.3, (50, tree.n_params))
    q[:, 1] += 0.9
    q = canonical(q, tree)
    with jax.enable_x64(True):
        numeric = jax.vmap(jax.jacfwd(lambda x: tree_markers(x, tree, xp=jnp)))(jnp.asarray(q[:3]))
    np.testing.assert_allclose(tree_jacobian(q[:3], tree), np.asarray(numeric), atol=1e-13)
    # a right-leg coordinate moves no left-leg marker
    knee = tree.param_names.index("knee_flexion")
    left_markers = [k for k, n in enumerate(tree.marker_names) if n.endswith("_l")]
    assert not tree.moves[left_markers, knee].any()
    fit = fit_tree_ls(tree, tree_markers(q, tree))
    assert angle_error(fit.q, q, tree).max() < 1e-9
