"""Timing the 3D lower limb (issue 17): bayesik's LS and B-IK against biorbd's IK, one run.

:func:`run_bench_tree` simulates ``n`` gait-like postures of
:func:`bayesik.models.lower_limb` (12 degrees of freedom, 14 markers; sigma
U[0.2, 2] mm) and times, on the same markers:

- ``ls``: :func:`bayesik.ls.tree.fit_tree_ls` as ``fit`` runs it (the cluster
  start, and the neutral start where a segment's cluster fixes nothing: never,
  here);
- ``ls-both-starts``: both starts on every frame;
- ``bayes``: :func:`bayesik.bayes.tree.fit_tree_posterior`, the default sampler
  (4 chains), with the share of frames whose every coordinate reaches R-hat <=
  1.01 and bulk ESS >= 1000 (``share_ok``);
- ``biorbd-ik``: ``biorbd.InverseKinematics`` (SciPy's Levenberg-Marquardt on
  biorbd's kinematics, each frame warm-started from the previous one), and
  ``opensim-ik``: OpenSim's ``InverseKinematicsSolver`` at its default
  accuracy 1e-5 on the same tree (:mod:`bayesik.io.osim`), each on the first
  ``biorbd_frames`` frames, where the package is installed; ``max_dq_rad`` is
  the largest difference from bayesik's LS over the frames where both found
  the same minimum (RSS within 1e-6), ``same_minimum`` their share.

Times are medians of ``repeats`` runs after a first, compiling one
(``first_run_s``); ``ratio_to_ls`` divides each per-frame time by bayesik's LS.
The simulated postures are independent draws, not a trajectory: the peers'
warm start from the previous frame is then far, which is why they miss
bayesik's minimum in some frames (``same_minimum``).
"""

from __future__ import annotations

import contextlib
import locale

import numpy as np
import pandas as pd

from bayesik.bench import _timed

TREE_COLUMNS = [
    "method",
    "frames",
    "per_frame_ms",
    "ratio_to_ls",
    "first_run_s",
    "share_ok",
    "rhat_max",
    "ess_bulk_min",
    "max_dq_rad",
    "same_minimum",
]


@contextlib.contextmanager
def kept_locale():
    """The process's locale as it was, after the block: reading a model into biorbd
    sets the C locale, which turns Python's default text encoding to ASCII for
    every file opened afterwards."""
    before = locale.setlocale(locale.LC_ALL)
    try:
        yield
    finally:
        locale.setlocale(locale.LC_ALL, before)


def biorbd_model(model):
    """``model`` as a ``biorbd.Model`` (through a ``.bioMod``), the locale kept."""
    import pathlib
    import tempfile

    import biorbd

    from bayesik.io.biomod import write_biomod

    with tempfile.TemporaryDirectory() as folder, kept_locale():
        path = write_biomod(model, pathlib.Path(folder) / f"{model.name}.bioMod")
        return biorbd.Model(str(path))


def _biorbd_ik(model, markers):  # -> (q, rss)
    """biorbd's IK of ``markers`` (n, M, 3) on ``model`` written as a .bioMod."""
    import io

    import biorbd

    ik = biorbd.InverseKinematics(biorbd_model(model), np.transpose(markers, (2, 1, 0)))
    with contextlib.redirect_stdout(io.StringIO()), kept_locale():  # it prints every 100th frame
        q = ik.solve("only_lm").T
    rss = np.array([2 * solution.cost for solution in ik.list_sol])
    return q, rss


def _opensim_ik(model, markers):
    from bayesik.io.osim import opensim_ik

    return opensim_ik(model, markers)


def _agreement(model, q_peer, markers, q_ours, rss_ours) -> dict:
    """The largest coordinate difference where a peer's IK found bayesik's minimum
    (RSS within 1e-6 of it), and the share of frames where it did."""
    from bayesik.kinematics.tree import canonical, tree_markers

    rss_peer = np.sum(np.nan_to_num(tree_markers(q_peer, model) - markers) ** 2, axis=(1, 2))
    same = rss_peer <= rss_ours * (1 + 1e-6)
    dq = np.abs(canonical(q_peer, model) - q_ours)
    dq = np.where(model.angle_mask, np.minimum(dq, 2 * np.pi - dq), dq)
    return {
        "max_dq_rad": float(dq[same].max()) if same.any() else np.nan,
        "same_minimum": float(np.mean(same)),
    }


def run_bench_tree(
    n: int = 1000,
    repeats: int = 3,
    seed: int = 0,
    biorbd_frames: int = 200,
    bayes: bool = True,
    progress=None,
) -> pd.DataFrame:
    """The table described in the module doc, one row per method."""
    from bayesik.bayes.tree import fit_tree_posterior
    from bayesik.ls.tree import fit_tree_ls
    from bayesik.models import lower_limb
    from bayesik.simulate import simulate_limb

    if n < 1 or repeats < 1:
        raise ValueError("n and repeats must be positive")
    say = progress or (lambda message: None)
    model = lower_limb()
    _, markers = simulate_limb(model, n, seed=seed)
    rows = []
    say(f"limb3d: LS on {n} frames")
    fit, first, median = _timed(lambda: fit_tree_ls(model, markers), repeats)
    rows.append(
        {"method": "ls", "frames": n, "per_frame_ms": 1e3 * median / n, "first_run_s": first}
    )
    _, first, median = _timed(
        lambda: fit_tree_ls(model, markers, starts=("cluster", "neutral")), repeats
    )
    rows.append(
        {
            "method": "ls-both-starts",
            "frames": n,
            "per_frame_ms": 1e3 * median / n,
            "first_run_s": first,
        }
    )
    if bayes:
        say(f"limb3d: B-IK on {n} frames")
        posterior, first, median = _timed(
            lambda: fit_tree_posterior(model, markers, fit=fit, seed=seed), max(1, repeats - 2)
        )
        rhat, ess = posterior.rhat[:, :-1], posterior.ess_bulk[:, :-1]
        ok = (rhat.max(axis=1) <= 1.01) & (ess.min(axis=1) >= 1000)
        rows.append(
            {
                "method": "bayes",
                "frames": n,
                "per_frame_ms": 1e3 * median / n,
                "first_run_s": first,
                "share_ok": float(np.mean(ok)),
                "rhat_max": float(np.nanmax(rhat)),
                "ess_bulk_min": float(np.nanmin(ess)),
            }
        )
    k = min(n, biorbd_frames)
    for method, package, solve in (
        ("biorbd-ik", "biorbd", lambda: _biorbd_ik(model, markers[:k])[0]),
        ("opensim-ik", "opensim", lambda: _opensim_ik(model, markers[:k])),
    ):
        try:
            __import__(package)
        except ImportError:
            say(f"limb3d: {package} is not installed; its row is left out")
            continue
        say(f"limb3d: {package}'s IK on {k} frames")
        q_peer, first, median = _timed(solve, 1)
        rows.append(
            {"method": method, "frames": k, "per_frame_ms": 1e3 * median / k, "first_run_s": first}
            | _agreement(model, q_peer, markers[:k], fit.q[:k], fit.rss[:k])
        )
    table = pd.DataFrame(rows)
    table["ratio_to_ls"] = table["per_frame_ms"] / table.loc[0, "per_frame_ms"]
    return table.reindex(columns=TREE_COLUMNS)


def format_bench_tree(table: pd.DataFrame) -> str:
    """The table as text, with the issue's targets beside it."""
    lines = [
        "12-DoF lower limb, 14 markers, sigma U[0.2, 2] mm (issue 17 targets: LS <= 0.1 ms "
        "per frame; full posterior <= 10 ms per frame with R-hat <= 1.01 and bulk ESS >= "
        "1000 on every coordinate in >= 99% of frames)",
        table.to_string(index=False, float_format=lambda v: f"{v:.4g}"),
    ]
    return "\n".join(lines)
