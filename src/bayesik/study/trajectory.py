"""The trajectory study (issue 18), after Pohl, Schofield & Ferber (J Biomech 2022).

**Truth.** One real stride: OpenSim's subject01 walk (``tests/data/opensim-core``,
Apache-2.0), its leg calibrated on the static trial, fitted frame by frame by
LS, low-passed (Butterworth, 6 Hz) and cut from one deepest thigh extension to
the next (75 frames at 60 Hz, 1.23 s; ``examples/lab/stride_truth.py`` made
``data/walk_stride.csv`` and ``data/walk_leg.toml``). A cubic spline through
it gives the pose and its velocity at :data:`RATE_HZ`.

**Markers** at :data:`RATE_HZ`, with noise whose sd varies over the stride,
``sigma(t) = sigma_mid (1 + 0.5 sin(2 pi t / T + u))`` with ``sigma_mid``
1 mm and a phase ``u`` drawn per simulation (0.5 to 1.5 mm). Designs:

- ``base``: that alone;
- ``gap``: the foot's markers unseen for :data:`GAP_FRACTION` of the stride
  (its middle), as an occlusion. The foot, not the shank: with the shank
  unseen, the thigh's markers fix the knee and the foot's the ankle, so the
  shank's angle stays determined (LS estimates every frame);
- ``sta``: soft-tissue artefact: every segment's cluster moves rigidly in the
  segment's frame, by :data:`STA_AMPLITUDE_M` times the proximal joint's angle
  (scaled to -1..1 over the stride) along a direction drawn per simulation:
  offsets that follow the joint angles, as the STA literature describes them
  (Leardini et al. 2005), which no method here models.

**Methods** (each sees the markers and the model only): per-frame LS
(multi-start, as ``bayesik fit`` runs it, NaN where the frame's markers do not
fix the pose; its Laplace interval); LS + a 4th-order zero-lag
Butterworth at 6 Hz (no interval); the extended Kalman/RTS smoother at the
trajectory fit's hyperparameters (its interval); per-frame B-IK (the default
sampler, the vague prior); trajectory B-IK (order 1, independent residuals,
4 x 1000 exact draws), the same with a noise sd varying over time (log sd
linear between knots 0.25 s apart), with AR(1) residuals (experimental), and
with every cluster moving rigidly on its segment by an offset that drifts
smoothly (``residual="cluster"``, experimental; scored on the pose).
Velocities are the smoothers' own, and the per-frame methods' central
differences (no interval).

**Metrics** per design, method, coordinate and quantity (pose, velocity):
bias, RMSE, mean 95% interval width and coverage over every frame of every
simulation where the method gives an estimate (``estimated``: the share of
frames it does). Angles in degrees (deg/s), positions in mm (mm/s).

Each simulation has its own random stream (``default_rng([seed, design,
sim])``), so results do not depend on which run first.
"""

from __future__ import annotations

import hashlib
import io
import json
import time
import warnings
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

DESIGNS = ("base", "gap", "sta")
METHODS = (
    "per-frame LS",
    "LS + Butterworth",
    "Kalman/RTS",
    "per-frame B-IK",
    "trajectory B-IK",
    "trajectory B-IK, varying sd",
    "trajectory B-IK, AR(1)",
    "trajectory B-IK, cluster offsets",
)
VARIANTS = {
    "trajectory B-IK, varying sd": {"noise": "varying"},
    "trajectory B-IK, AR(1)": {"residual": "ar1"},
    "trajectory B-IK, cluster offsets": {"residual": "cluster"},
}
"""The trajectory models beside the default one: ``fit_trajectory`` options."""
RATE_HZ = 200.0
SIGMA_MID_M = 1e-3
GAP_FRACTION = 0.2
GAP_SEGMENT = 2
"""The segment the gap design hides (the foot)."""
STA_AMPLITUDE_M = (0.010, 0.006, 0.004)
"""Thigh, shank and foot clusters' largest rigid offset (m): thigh artefact is the
largest in the literature, 10 to 30 mm; shank 5 to 10 mm."""
QUANTITIES = ("pose", "velocity")
SCORE_COLUMNS = ["design", "sim", "method", "coordinate", "quantity", "estimated",
                 "bias", "mse", "width", "covered"]  # fmt: skip


def load_stride():
    """The leg's model file and the stride's truth at 60 Hz: ``(model_file, time_s, q)``."""
    from bayesik.io import read_model

    data = resources.files("bayesik.study") / "data"
    with resources.as_file(data / "walk_leg.toml") as path:
        model_file = read_model(path)
    with resources.as_file(data / "walk_stride.csv") as path:
        table = pd.read_csv(path)
    q = table[list(model_file.model.param_names)].to_numpy()
    return model_file, table["time"].to_numpy(), q


def truth_at(rate_hz: float = RATE_HZ):
    """The stride resampled: ``(time_s, q, velocity)`` at ``rate_hz`` (a cubic spline)."""
    from scipy.interpolate import CubicSpline

    _, time_s, q = load_stride()
    spline = CubicSpline(time_s, q, axis=0)
    t = np.arange(0.0, time_s[-1] + 1e-12, 1.0 / rate_hz)
    return t, spline(t), spline(t, 1)


def simulate_trial(model, t, q, design: str, sim: int, seed: int):
    """The markers of one simulation of ``design`` (T, m, 2), NaN where unseen."""
    from bayesik.kinematics import chain_markers

    rng = np.random.default_rng([seed, DESIGNS.index(design), sim])
    markers = chain_markers(q, model)
    period = t[-1] + (t[1] - t[0])
    sigma = SIGMA_MID_M * (1 + 0.5 * np.sin(2 * np.pi * t / period + rng.uniform(0, 2 * np.pi)))
    noise = sigma[:, None, None] * rng.standard_normal(markers.shape)
    if design == "sta":
        directions = rng.standard_normal((len(STA_AMPLITUDE_M), 2))
        markers = markers + sta_offsets(model, q, directions)
    markers = markers + noise
    if design == "gap":
        n = len(t)
        width = int(round(GAP_FRACTION * n))
        start = (n - width) // 2
        markers[start : start + width, np.asarray(model.marker_segment) == GAP_SEGMENT] = np.nan
    return markers


def sta_offsets(model, q, directions) -> np.ndarray:
    """The artefact of the ``sta`` design (T, m, 2): segment ``s``'s cluster moved
    rigidly, in the segment's frame, along ``directions[s]`` by
    ``STA_AMPLITUDE_M[s]`` times its proximal joint's angle scaled to -1..1 over
    the stride."""
    psi = np.cumsum(q[:, 2:], axis=1)  # each segment's absolute angle
    segments = np.asarray(model.marker_segment)
    offsets = np.zeros((len(q), model.n_markers, 2))
    for s, amplitude in enumerate(STA_AMPLITUDE_M):
        angle = q[:, 2 + s]
        scaled = 2 * (angle - angle.min()) / (angle.max() - angle.min()) - 1
        unit = np.asarray(directions[s]) / np.linalg.norm(directions[s])
        local = amplitude * scaled[:, None] * unit
        c, sn = np.cos(psi[:, s]), np.sin(psi[:, s])
        x = c * local[:, 0] - sn * local[:, 1]
        world = np.stack([x, sn * local[:, 0] + c * local[:, 1]], axis=1)
        offsets[:, segments == s] = world[:, None, :]
    return offsets


def _ls(obs):
    """Multi-start LS as ``bayesik fit`` runs it: NaN where ``J^T J`` is singular
    (the frame's markers do not fix its pose)."""
    from bayesik import ls

    fit = ls.fit_multistart(obs)
    singular = ls.is_singular(fit.jtj)[:, None]
    q = np.where(singular, np.nan, fit.result.q)
    sd = np.where(singular, np.nan, np.sqrt(np.diagonal(fit.result.cov, axis1=-2, axis2=-1)))
    return q, sd


def _unwrap(q, angle_mask):
    """Angles unwrapped over the frames where they are finite."""
    q = q.copy()
    for j in np.flatnonzero(angle_mask):
        finite = np.isfinite(q[:, j])
        q[finite, j] = np.unwrap(q[finite, j])
    return q


def estimate(obs, rate_hz: float, seed: int) -> dict:
    """Every method's estimates of one simulated trial.

    Returns ``{method: (q, q_low, q_high, velocity, velocity_low, velocity_high)}``,
    each (T, d), NaN where the method gives none.
    """
    from bayesik.bayes import fit_posterior
    from bayesik.kinematics import chain_jacobian
    from bayesik.trajectory import fit_trajectory
    from bayesik.trajectory.baselines import kalman_smoother, lowpass_ls
    from bayesik.trajectory.sample import sample_trajectory

    model = obs.model
    mask = np.asarray(model.angle_mask)
    none = np.full((obs.n_poses, model.n_params), np.nan)
    q_ls, sd_ls = _ls(obs)
    q_ls = _unwrap(q_ls, mask)
    velocity_ls = np.gradient(q_ls, axis=0) * rate_hz
    half = 1.96 * sd_ls
    results = {"per-frame LS": (q_ls, q_ls - half, q_ls + half, velocity_ls, none, none)}
    low = lowpass_ls(q_ls, rate_hz, angle_mask=mask)
    results["LS + Butterworth"] = (low, none, none, np.gradient(low, axis=0) * rate_hz, none, none)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        fit = fit_trajectory(obs, rate_hz)
        posterior = sample_trajectory(fit, seed=seed)
    first = q_ls[np.flatnonzero(np.all(np.isfinite(q_ls), axis=1))[0]]
    kalman = kalman_smoother(
        lambda q: chain_jacobian(q, model), obs.markers_m, rate_hz, fit.density, fit.sigma_m, first
    )
    results["Kalman/RTS"] = (
        kalman.q,
        kalman.q - 1.96 * kalman.q_sd,
        kalman.q + 1.96 * kalman.q_sd,
        kalman.velocity,
        kalman.velocity - 1.96 * kalman.velocity_sd,
        kalman.velocity + 1.96 * kalman.velocity_sd,
    )
    seen = np.flatnonzero(np.all(np.isfinite(q_ls), axis=1))
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        frames = fit_posterior(obs.subset(seen), seed=seed)
    mean, lo, hi = (none.copy() for _ in range(3))
    mean[seen] = frames.mean
    lo[seen], hi[seen] = frames.interval(0.95)
    unwrapped = _unwrap(mean, mask)  # the interval moves with its mean
    lo, hi, mean = lo + unwrapped - mean, hi + unwrapped - mean, unwrapped
    results["per-frame B-IK"] = (mean, lo, hi, np.gradient(mean, axis=0) * rate_hz, none, none)
    d = model.n_params  # the pose (a cluster model's offsets follow it)
    results["trajectory B-IK"] = _draw_summaries(posterior, d)
    for method, options in VARIANTS.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            variant = sample_trajectory(fit_trajectory(obs, rate_hz, **options), seed=seed)
        results[method] = _draw_summaries(variant, d)
    return results


def _draw_summaries(posterior, d: int) -> tuple:
    """A trajectory posterior's ``(q, q_low, q_high, velocity, velocity_low,
    velocity_high)`` (means and 95% intervals) of its first ``d`` coordinates."""
    values = (
        posterior.q.mean(axis=(0, 1)),
        *posterior.interval("q"),
        posterior.velocity.mean(axis=(0, 1)),
        *posterior.interval("velocity"),
    )
    return tuple(value[..., :d] for value in values)


def score(results: dict, q_true, velocity_true, model, design: str, sim: int) -> list[dict]:
    """One row per method, coordinate and quantity: the sums the table averages (a
    pose's angle is scored on the branch of the estimate)."""
    from bayesik.kinematics import branch_shift

    rows = []
    mask = np.asarray(model.angle_mask)
    for method, (q, q_lo, q_hi, v, v_lo, v_hi) in results.items():
        for quantity, (centre, lo, hi, truth) in (
            ("pose", (q, q_lo, q_hi, q_true)),
            ("velocity", (v, v_lo, v_hi, velocity_true)),
        ):
            for j, name in enumerate(model.param_names):
                scale = np.degrees(1.0) if mask[j] else 1e3
                target = truth[:, j]
                if quantity == "pose" and mask[j]:
                    target = target + np.nan_to_num(branch_shift(target, centre[:, j]))
                finite = np.isfinite(centre[:, j])
                error = (centre[finite, j] - target[finite]) * scale
                has_interval = finite & np.isfinite(lo[:, j]) & np.isfinite(hi[:, j])
                inside = (lo[has_interval, j] <= target[has_interval]) & (
                    target[has_interval] <= hi[has_interval, j]
                )
                rows.append(
                    {
                        "design": design,
                        "sim": sim,
                        "method": method,
                        "coordinate": name,
                        "quantity": quantity,
                        "estimated": float(finite.mean()),
                        "bias": float(error.mean()) if error.size else np.nan,
                        "mse": float(np.mean(error**2)) if error.size else np.nan,
                        "width": float(np.mean((hi - lo)[has_interval, j]) * scale)
                        if has_interval.any()
                        else np.nan,
                        "covered": float(inside.mean()) if has_interval.any() else np.nan,
                    }
                )
    return rows


def trajectory_table(scores: pd.DataFrame) -> pd.DataFrame:
    """Per design, method, coordinate and quantity: bias, RMSE, width, coverage, estimated."""
    grouped = scores.groupby(["design", "quantity", "coordinate", "method"], sort=False)
    table = grouped.agg(
        n_sims=("sim", "nunique"),
        estimated=("estimated", "mean"),
        bias=("bias", "mean"),
        rmse=("mse", lambda m: float(np.sqrt(np.nanmean(m)))),
        width_95=("width", "mean"),
        coverage_95=("covered", "mean"),
    )
    return table.reset_index()


RUN_FILE = "trajectory_run.json"
"""What a run was started with (its seed, designs and code), for ``resume``."""


def run_trajectory_study(
    out_dir,
    n: int = 100,
    seed: int = 0,
    designs=DESIGNS,
    progress: bool = True,
    resume: bool = False,
) -> dict:
    """Run ``n`` simulations of every design; write ``trajectory_scores.csv`` (one row
    per simulation, method, coordinate and quantity, appended as each simulation
    ends, so a killed run keeps what it did, every design's simulation ``i``
    before any design's ``i + 1``), ``trajectory_table.csv`` and ``.md``.

    With ``resume``, a killed run in ``out_dir`` goes on: the simulations it
    finished are kept, one cut off mid-write is run again, and the rest are run
    (``n`` may exceed the first run's). The seed, the designs and the code
    (:func:`code_fingerprint`) must be the first run's (:data:`RUN_FILE`); each
    simulation's own stream makes the result the same as one uninterrupted run.

    Returns ``{name: path}``.
    """
    from bayesik.io.tables import read_csv, write_csv_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model_file, _, _ = load_stride()
    model = model_file.model
    t, q_true, velocity_true = truth_at(RATE_HZ)
    scores_path = out / "trajectory_scores.csv"
    started = {"seed": int(seed), "designs": list(designs), "code": code_fingerprint()}
    if resume:
        done = _finished_simulations(out, started, len(METHODS) * model.n_params * len(QUANTITIES))
    else:
        scores_path.unlink(missing_ok=True)
        (out / RUN_FILE).write_text(json.dumps(started) + "\n")
        done = set()
    start = time.perf_counter()
    # simulation-major: a run stopped early has as many simulations of every design
    # (each has its own stream, so the order changes no number)
    for sim in range(n):
        for design in designs:
            if (design, sim) in done:
                continue
            _run_simulation(scores_path, model, t, q_true, velocity_true, design, sim, seed)
            if progress:
                print(
                    f"trajectory study: {design} {sim + 1}/{n} "
                    f"({time.perf_counter() - start:.0f} s)",
                    flush=True,
                )
    scores = read_csv(scores_path)
    table = trajectory_table(scores[scores["sim"] < n])
    write_csv_atomic(table, out / "trajectory_table.csv")
    markdown = out / "trajectory_table.md"
    markdown.write_text(format_table(table, n, seed))
    return {"scores": scores_path, "table": out / "trajectory_table.csv", "markdown": markdown}


def _run_simulation(scores_path, model, t, q_true, velocity_true, design, sim, seed) -> None:
    """Simulate, estimate and score one trial; append its rows to ``scores_path``."""
    from bayesik.io.tables import csv_text
    from bayesik.observation import ChainObservation

    markers = simulate_trial(model, t, q_true, design, sim, seed)
    results = estimate(ChainObservation(model, markers), RATE_HZ, seed + sim)
    rows = pd.DataFrame(score(results, q_true, velocity_true, model, design, sim))
    header = not scores_path.exists()
    with scores_path.open("a") as file:
        file.write(csv_text(rows, header=header))


def code_fingerprint() -> str:
    """A hash of this bayesik's Python source: a run resumes only under the code it
    started with."""
    package = resources.files("bayesik")
    digest = hashlib.sha256()
    for path in sorted(Path(str(package)).rglob("*.py")):
        digest.update(str(path.relative_to(Path(str(package)))).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _finished_simulations(out: Path, started: dict, rows_each: int) -> set:
    """The ``(design, sim)`` a killed run in ``out`` finished; its scores file is cut
    back to them (a simulation cut off mid-write is dropped, to be run again)."""
    from bayesik.io.tables import read_csv, write_csv_atomic

    run_file = out / RUN_FILE
    if not run_file.exists():
        raise ValueError(f"{out} holds no trajectory study to resume (no {RUN_FILE})")
    first = json.loads(run_file.read_text())
    if first.get("code") != started["code"]:
        raise ValueError(
            f"{out} holds a trajectory study run by other code than this bayesik's: "
            "resuming would mix two versions' estimates; run it again (--overwrite)"
        )
    if first != started:
        raise ValueError(
            f"{out} holds a trajectory study of seed {first['seed']}, designs "
            f"{', '.join(first['designs'])}: resume it with the same"
        )
    scores_path = out / "trajectory_scores.csv"
    text = scores_path.read_text() if scores_path.exists() else ""
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]  # cut off mid-line
    if len(lines) < 2:
        scores_path.unlink(missing_ok=True)
        return set()
    scores = read_csv(io.StringIO("".join(lines)))
    counts = scores.groupby(["design", "sim"]).size()
    done = set(counts.index[counts == rows_each])
    kept = scores[[(d, s) in done for d, s in zip(scores["design"], scores["sim"], strict=True)]]
    write_csv_atomic(kept, scores_path)
    return done


def format_table(table: pd.DataFrame, n: int, seed: int) -> str:
    """The table as Markdown: one block per design and quantity."""
    lines = [
        f"# Trajectory study: one real stride, {n} simulations per design (seed {seed})",
        "",
        f"Markers at {RATE_HZ:g} Hz, noise sd 0.5-1.5 mm varying over the stride. Angles "
        "in deg (deg/s), positions in mm (mm/s); width and coverage of the 95% "
        "intervals; `estimated`: share of frames with an estimate.",
    ]
    for (design, quantity), block in table.groupby(["design", "quantity"], sort=False):
        lines += ["", f"## {design}, {quantity}", ""]
        lines += ["| coordinate | method | bias | RMSE | width | coverage | estimated |",
                  "|---|---|---|---|---|---|---|"]  # fmt: skip
        for row in block.itertuples():

            def cell(value, form):
                return "" if not np.isfinite(value) else format(value, form)

            lines.append(
                f"| {row.coordinate} | {row.method} | {cell(row.bias, '.3f')} | "
                f"{cell(row.rmse, '.3f')} | {cell(row.width_95, '.3f')} | "
                f"{cell(row.coverage_95, '.1%')} | {cell(row.estimated, '.0%')} |"
            )
    return "\n".join(lines) + "\n"
