"""A session of trials fitted as tasks: serially, on a local Dask cluster, or on any.

:func:`run_session` plans every trial (reads its files, calibrates its model
if the manifest asks, splits a long trial into parts of
:attr:`SessionOptions.task_frames` frames) and runs the tasks:

- a trial of one part is one task, :func:`fit_trial`, which writes its folder
  ``DIR/trials/<trial>/`` as ``bayesik fit`` does (all or nothing);
- a longer trial's parts are tasks of their own (:func:`fit_trial_part`, each
  writing its posterior into ``DIR/trials/.parts-<trial>/``), and a last task
  (:func:`join_trial`) joins them in order into the trial's folder.

Each frame draws from its own random stream, so serial runs, clusters and any
split give identical estimates. A task never raises for a trial's own problem
(a bad file, a failure inside the fit): it returns the one-line reason, the
trial is reported failed and the others go on. A worker that dies is Dask's
to handle: its task runs again elsewhere (``distributed.scheduler.allowed-failures``
times), then the trial is reported failed. ``DIR/session.csv`` is rewritten
as each trial finishes, so a session stopped half way keeps its table.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import pathlib
import shutil
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bayesik.batch.manifest import Trial
from bayesik.io.errors import BadInput, OutputFolderError, bad_input_message
from bayesik.io.output import STAGING_PREFIX, folder_lock
from bayesik.io.tables import write_csv_atomic

TASK_FRAMES = 5000
"""Frames per task: a longer trial is split into parts of this many frames."""

PARTS_PREFIX = ".parts-"

WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
    "BAYESIK_THREADS": "1",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
}
"""Each worker runs one task on one thread: BLAS, JAX (XLA), Numba and bayesik's own
diagnostics pinned, so N workers use N cores and do not oversubscribe them."""

SESSION_COLUMNS = (
    "trial",
    "status",
    "frames",
    "frames_ok",
    "sigma_ls_median_mm",
    "flags",
    "parts",
    "wall_s",
    "peak_memory_mb",
    "worker",
    "folder",
    "error",
)
"""The columns of ``session.csv``: one row per trial."""


@dataclass(frozen=True)
class SessionOptions:
    """The session's options for ``fit`` (a manifest's per-trial columns override
    them) and how it is split into tasks."""

    units: str | None = None
    prior: str = "vague"
    sampler: str = "default"
    seed: int = 0
    bayes_every: int = 1
    chunk_frames: int | None = None
    misfit_mm: float = 2.0
    reference_frame: int | None = None
    task_frames: int = TASK_FRAMES
    ls_only: bool = False

    def for_trial(self, trial: Trial) -> SessionOptions:
        """A trial's options: the manifest's over the session's (``ls_only`` wins)."""
        options = dataclasses.replace(self, **trial.options)
        return dataclasses.replace(options, bayes_every=0) if self.ls_only else options


@dataclass(frozen=True)
class TrialPlan:
    """A trial ready to run: its model file (calibrated if need be), frame count and parts."""

    trial: Trial
    model: pathlib.Path
    options: SessionOptions
    n_frames: int
    parts: tuple[tuple[int, int], ...]
    folder: pathlib.Path

    @property
    def parts_folder(self) -> pathlib.Path:
        return self.folder.parent / f"{PARTS_PREFIX}{self.trial.name}"


@dataclass(frozen=True)
class PartFailure:
    """A part that failed: its one-line reason (see :func:`fit_trial_part`)."""

    reason: str


@dataclass
class SessionResult:
    """What :func:`run_session` produced: the session table and the wall time."""

    table: pd.DataFrame
    wall_s: float
    engine: str
    dashboard: str | None = None
    files: list = field(default_factory=list)


def one_line(problem: BaseException) -> str:
    """A problem's one-line reason, as ``bayesik fit`` would print it."""
    if isinstance(problem, BadInput):
        return bad_input_message(problem)
    if isinstance(problem, MemoryError):
        return "out of memory"
    text = str(problem).strip().splitlines()
    return f"{type(problem).__name__}: {text[0]}" if text else type(problem).__name__


# ----------------------------------------------------------------------------- the tasks


def _recording(plan: TrialPlan):
    from bayesik.io import load_recording

    options = plan.options
    return load_recording(plan.model, plan.trial.markers, options.units, options.reference_frame)


def _fit_options(options: SessionOptions, model_file):
    from bayesik.recording import CHUNK_FRAMES, FitOptions, prior_for

    return FitOptions(
        prior=prior_for(options.prior, model_file),
        sampler=options.sampler,
        seed=options.seed,
        bayes_every=options.bayes_every,
        chunk_frames=options.chunk_frames or CHUNK_FRAMES,
        progress=False,
        misfit_sigma_m=options.misfit_mm * 1e-3,
    )


def _peak_memory_mb() -> float:
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux, bytes on macOS
    return peak / (1024 * 1024 if sys.platform == "darwin" else 1024)


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return "serial"


def _config(plan: TrialPlan) -> dict:
    options = plan.options
    return {
        "command": "bayesik batch",
        "trial": plan.trial.name,
        "model": str(plan.model),
        "markers": str(plan.trial.markers),
        "units": options.units,
        "parts": [list(part) for part in plan.parts],
    }


def _row(plan: TrialPlan, start: float, result=None, error: str = "") -> dict:
    """The session table's row of a trial (``result``: its FitResult, None if it failed)."""
    row = {
        "trial": plan.trial.name,
        "status": "failed" if result is None else "ok",
        "frames": plan.n_frames,
        "frames_ok": math.nan,
        "sigma_ls_median_mm": math.nan,
        "flags": "",
        "parts": len(plan.parts),
        "wall_s": time.perf_counter() - start,
        "peak_memory_mb": _peak_memory_mb(),
        "worker": _worker_name(),
        "folder": str(plan.folder) if result is not None else "",
        "error": error,
    }
    if result is not None:
        row.update(_table_summary(result.table))
    return row


def _table_summary(table: pd.DataFrame) -> dict:
    from bayesik.recording import status_counts

    counts = status_counts(table["status"])
    sigma = float(table["sigma_ls"].median())  # NaN-skipping; NaN if no frame was fitted
    return {
        "frames_ok": counts.get("ok", 0),
        "sigma_ls_median_mm": sigma * 1e3,
        "flags": " ".join(f"{name}:{n}" for name, n in counts.items() if name != "ok"),
    }


def fit_trial(plan: TrialPlan) -> dict:
    """Task: fit a one-part trial into its folder, as ``bayesik fit`` does; its row."""
    from bayesik.recording import write_fit

    start = time.perf_counter()
    try:
        recording = _recording(plan)
        options = _fit_options(plan.options, recording.model_file)
        result = write_fit(recording, plan.folder, options, _config(plan), overwrite=True)
    except Exception as problem:  # the trial fails, the session goes on
        return _row(plan, start, error=one_line(problem))
    return _row(plan, start, result)


def fit_trial_part(plan: TrialPlan, index: int):
    """Task: fit part ``index`` of a trial, its posterior into the trial's parts folder.
    Returns the :class:`~bayesik.recording.FitPart`, or a :class:`PartFailure`."""
    from bayesik.recording import fit_part

    start = time.perf_counter()
    first, stop = plan.parts[index]
    try:
        recording = _recording(plan)
        options = _fit_options(plan.options, recording.model_file)
        plan.parts_folder.mkdir(parents=True, exist_ok=True)
        path = plan.parts_folder / f"part-{index:05d}.nc"
        path.unlink(missing_ok=True)  # a retried part starts its file again
        part = fit_part(recording, first, stop, options, path if options.bayes_every else None)
    except Exception as problem:
        return PartFailure(one_line(problem))
    part.timings_s["task_s"] = time.perf_counter() - start
    part.timings_s["peak_memory_mb"] = _peak_memory_mb()
    return part


def join_trial(plan: TrialPlan, parts: list) -> dict:
    """Task: join a trial's fitted parts into its folder; its row (``wall_s`` the
    time of all its tasks, ``peak_memory_mb`` the largest of their workers'). The
    parts folder is removed whatever happens."""
    from bayesik.recording import write_fit

    start = time.perf_counter()
    try:
        failed = [part for part in parts if isinstance(part, PartFailure)]
        if failed:
            return _row(plan, start, error=failed[0].reason)
        # the parts' own task time and memory are the session table's, not the fit's
        task_s = sum(part.timings_s.pop("task_s") for part in parts)
        peaks = [part.timings_s.pop("peak_memory_mb") for part in parts]
        recording = _recording(plan)
        options = _fit_options(plan.options, recording.model_file)
        result = write_fit(
            recording, plan.folder, options, _config(plan), overwrite=True, parts=parts
        )
        row = _row(plan, start, result)
        row["wall_s"] += task_s
        row["peak_memory_mb"] = max(row["peak_memory_mb"], *peaks)
        return row
    except Exception as problem:
        return _row(plan, start, error=one_line(problem))
    finally:
        shutil.rmtree(plan.parts_folder, ignore_errors=True)


# ----------------------------------------------------------------------------- planning


def _parts(n_frames: int, task_frames: int) -> tuple[tuple[int, int], ...]:
    bounds = list(range(0, n_frames, task_frames)) + [n_frames]
    return tuple(zip(bounds[:-1], bounds[1:], strict=True)) or ((0, 0),)


def plan_trial(trial: Trial, options: SessionOptions, out: pathlib.Path) -> TrialPlan:
    """Read a trial's files (calibrating its model first if the manifest asks) and
    split it into parts; raises :class:`~bayesik.io.BadInput` as ``fit`` would."""
    from bayesik.io import load_recording

    options = options.for_trial(trial)
    model = trial.model
    if model is None:
        from bayesik.calibration import write_calibrated_model

        model = out / "models" / f"{trial.name}.toml"
        model.parent.mkdir(parents=True, exist_ok=True)
        write_calibrated_model(trial.template, trial.static, model, overwrite=True)
    recording = load_recording(model, trial.markers, options.units, options.reference_frame)
    _fit_options(options, recording.model_file)  # a bad prior or option fails here, not later
    n_frames = recording.n_frames
    folder = out / "trials" / trial.name
    return TrialPlan(trial, model, options, n_frames, _parts(n_frames, options.task_frames), folder)


def finished(folder: pathlib.Path) -> bool:
    """A trial's folder is complete: it lands whole, with its ``config.json``."""
    return (folder / "config.json").is_file() and (folder / "estimates.csv").is_file()


def resumed_row(trial: Trial, folder: pathlib.Path) -> dict:
    """The row of a trial finished by an earlier run, from its files."""
    config = json.loads((folder / "config.json").read_text())
    table = pd.read_csv(folder / "estimates.csv", usecols=["sigma_ls", "status"])
    row = dict.fromkeys(SESSION_COLUMNS, "")
    row.update(
        {
            "trial": trial.name,
            "status": "ok (earlier run)",
            "frames": config.get("n_frames", len(table)),
            "parts": len(config.get("parts", [[0, 0]])),
            "wall_s": config.get("timings_s", {}).get("total_s", math.nan),
            "peak_memory_mb": math.nan,
            "worker": "",
            "folder": str(folder),
        }
    )
    row.update(_table_summary(table))
    return row


def _clean_leftovers(trials_dir: pathlib.Path) -> None:
    """Remove what a killed earlier run left: parts folders and staging folders."""
    if not trials_dir.is_dir():
        return
    for entry in trials_dir.iterdir():
        if entry.name.startswith((PARTS_PREFIX, STAGING_PREFIX)) and entry.is_dir():
            shutil.rmtree(entry, ignore_errors=True)


# ----------------------------------------------------------------------------- running


class _Progress:
    """One bar for the session: frames done, with trials done beside it."""

    def __init__(self, total_frames: int, n_trials: int, enabled: bool):
        self.n_trials, self.done = n_trials, 0
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total_frames, unit="frame", desc="bayesik batch", file=sys.stderr)
            self.bar.set_postfix_str(f"trials 0/{n_trials}")

    def frames(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def trial(self) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.set_postfix_str(f"trials {self.done}/{self.n_trials}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _serial(plans: list[TrialPlan], progress: _Progress, record) -> None:
    for plan in plans:
        if len(plan.parts) == 1:
            row = fit_trial(plan)
            progress.frames(plan.n_frames)
        else:
            parts = []
            for index, (first, stop) in enumerate(plan.parts):
                parts.append(fit_trial_part(plan, index))
                progress.frames(stop - first)
            row = join_trial(plan, parts)
        record(row)
        progress.trial()


def _on_dask(client, plans: list[TrialPlan], progress: _Progress, record) -> None:
    """Submit every trial's tasks and record each trial as its last task ends.

    Task keys carry a token of this session, so two sessions on one scheduler
    never share a task; a part's result is let go once its trial is joined.
    """
    import uuid

    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures, parts_of = {}, {}
    for plan in plans:
        name = f"{plan.trial.name}-{token}"
        if len(plan.parts) == 1:
            future = client.submit(fit_trial, plan, key=f"trial-{name}", pure=False)
            futures[future] = ("trial", plan, plan.n_frames)
            continue
        parts = [
            client.submit(fit_trial_part, plan, i, key=f"part-{name}-{i}", pure=False)
            for i in range(len(plan.parts))
        ]
        for future, (first, stop) in zip(parts, plan.parts, strict=True):
            futures[future] = ("part", plan, stop - first)
        parts_of[plan.trial.name] = parts
        future = client.submit(join_trial, plan, parts, key=f"join-{name}", pure=False)
        futures[future] = ("trial", plan, 0)
    completed = as_completed(list(futures))
    for future in completed:
        kind, plan, n_frames = futures.pop(future)
        progress.frames(n_frames)
        if kind == "part":
            continue
        parts = parts_of.pop(plan.trial.name, [])
        try:
            row = future.result()
        except Exception as problem:  # its worker died (killed, out of memory) every time
            client.cancel(parts)
            distributed_wait(parts)
            shutil.rmtree(plan.parts_folder, ignore_errors=True)
            reason = one_line(problem)
            if type(problem).__name__ == "KilledWorker":
                reason = "its worker died each time it was tried (killed, or out of memory)"
            row = _row(plan, time.perf_counter(), error=reason)
            row.update(wall_s=math.nan, peak_memory_mb=math.nan, worker="")
        del future, parts
        record(row)
        progress.trial()


def distributed_wait(futures) -> None:
    """Wait until ``futures`` have finished or been cancelled."""
    from distributed import wait

    if futures:
        with contextlib.suppress(Exception):  # cancelled ones raise once they are
            wait(futures)


def default_workers() -> int:
    """One worker per core this process may use."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


@contextlib.contextmanager
def dask_client(workers: int | None, scheduler: str | None):
    """A Dask client: on the cluster at ``scheduler``, or on a new local cluster of
    ``workers`` processes (default one per core), one thread each."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    import dask

    n = workers or default_workers()
    # pre-spawn: set before the worker process imports anything (env= comes later)
    environ = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **WORKER_ENV}
    with (
        dask.config.set({"distributed.nanny.pre-spawn-environ": environ}),
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            env=WORKER_ENV,
            silence_logs=logging.ERROR,
            dashboard_address=":0",
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_session(
    trials: list[Trial],
    out,
    options: SessionOptions = SessionOptions(),
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = False,
) -> SessionResult:
    """Fit every trial of a session into ``out``.

    Parameters
    ----------
    trials : list of Trial
    out : path-like
        Gets ``trials/<trial>/`` (the files of ``bayesik fit``), ``session.csv``
        (:data:`SESSION_COLUMNS`), ``session.png`` and, for calibrated trials,
        ``models/<trial>.toml``.
    options : SessionOptions
    workers : int, optional
        Local cluster size (default one worker process per core); 0 runs every
        task here, in order, without Dask.
    scheduler : str, optional
        The address of a running Dask scheduler to use instead.
    resume : bool
        Skip trials whose folder an earlier run finished.
    overwrite : bool
        Refit every trial into a folder that holds an earlier session.
    progress : bool
        One progress bar for the session (frames, and trials done), on stderr.
    """
    start = time.perf_counter()
    out = pathlib.Path(out).absolute()
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{out} is a file, not a folder")
    if out.is_dir() and any(out.iterdir()) and not (resume or overwrite):
        raise OutputFolderError(
            f"{out} holds files: --resume continues that session, --overwrite refits it"
        )
    with folder_lock(out, "batch"):
        out.mkdir(parents=True, exist_ok=True)
        trials_dir = out / "trials"
        _clean_leftovers(trials_dir)
        rows: dict[str, dict] = {}
        order = [trial.name for trial in trials]
        plans = []
        for trial in trials:
            folder = trials_dir / trial.name
            if resume and finished(folder):
                try:
                    rows[trial.name] = resumed_row(trial, folder)
                    continue
                except Exception:  # unreadable: fitted again
                    pass
            try:
                plans.append(plan_trial(trial, options, out))
            except Exception as problem:  # the trial fails, the session goes on
                rows[trial.name] = {
                    **dict.fromkeys(SESSION_COLUMNS, ""),
                    "trial": trial.name,
                    "status": "failed",
                    "error": one_line(problem),
                }

        def record(row: dict) -> None:
            rows[row["trial"]] = row
            write_session_table(out, rows, order)

        write_session_table(out, rows, order)
        bar = _Progress(sum(p.n_frames for p in plans), len(plans), progress)
        dashboard = None
        try:
            if workers == 0 and scheduler is None:
                engine = "serial"
                _serial(plans, bar, record)
            else:
                with dask_client(workers, scheduler) as client:
                    dashboard = client.dashboard_link
                    engine = f"dask ({len(client.scheduler_info()['workers'])} workers)"
                    if progress:
                        print(f"bayesik batch: Dask dashboard at {dashboard}", file=sys.stderr)
                    _on_dask(client, plans, bar, record)
        finally:
            bar.close()
        table = write_session_table(out, rows, order)
        files = ["session.csv"]
        if plot_session(out, table):
            files.append("session.png")
    return SessionResult(table, time.perf_counter() - start, engine, dashboard, files)


def write_session_table(out: pathlib.Path, rows: dict, order: list[str]) -> pd.DataFrame:
    """``session.csv``: the rows so far, in the session's order (atomically)."""
    table = pd.DataFrame(
        [rows[name] for name in order if name in rows], columns=list(SESSION_COLUMNS)
    )
    write_csv_atomic(table, out / "session.csv")
    return table


def plot_session(out: pathlib.Path, table: pd.DataFrame, max_trials: int = 60) -> bool:
    """``session.png``: each finished trial's first angle over its duration (0-100%),
    posterior mean and 95% band (LS where no B-IK ran). False if no trial finished."""
    from matplotlib.figure import Figure

    from bayesik.io.output import save_figure

    done = table[table["status"].astype(str).str.startswith("ok")].head(max_trials)
    curves = []
    for _, row in done.iterrows():
        folder = pathlib.Path(row["folder"])
        config = json.loads((folder / "config.json").read_text())
        estimates = pd.read_csv(folder / "estimates.csv")
        name = _first_angle(config, estimates)
        if name is None:
            continue
        curves.append((row["trial"], name, estimates))
    if not curves:
        return False
    figure = Figure(figsize=(8, 4.5))
    ax = figure.subplots()
    for trial, name, estimates in curves:
        x = np.linspace(0, 100, len(estimates))
        mean = estimates[f"{name}_mean"].to_numpy(dtype=float)
        bayes = np.isfinite(mean)
        ls_values = estimates[f"{name}_ls"].to_numpy(dtype=float)
        # the posterior mean where B-IK ran (every K-th frame), LS between
        centre = np.where(bayes, mean, ls_values)
        band = bayes if bayes.any() else np.isfinite(ls_values)
        if bayes.any():  # the band over the frames B-IK ran on
            low = estimates[f"{name}_ci_low"].to_numpy(dtype=float)
            high = estimates[f"{name}_ci_high"].to_numpy(dtype=float)
        elif f"{name}_ls_sd" in estimates:
            half = 1.96 * estimates[f"{name}_ls_sd"].to_numpy(dtype=float)
            low, high = centre - half, centre + half
        else:  # a named coordinate has no LS sd of its own
            low = high = centre
        scale = 1.0 if name.endswith("_deg") else np.degrees(1.0)
        (line,) = ax.plot(x, centre * scale, lw=0.8, label=trial if len(curves) <= 12 else None)
        ax.fill_between(
            x[band], low[band] * scale, high[band] * scale, color=line.get_color(), alpha=0.2, lw=0
        )
    names = sorted({name for _, name, _ in curves})
    ax.set_xlabel("% of the trial")
    ax.set_ylabel(f"{', '.join(n.removesuffix('_deg') for n in names)} (deg)")
    ax.set_title(
        f"{len(curves)} trials: posterior mean and 95% band (LS +- 1.96 sd where LS only)",
        fontsize=9,
    )
    if len(curves) <= 12:
        ax.legend(fontsize=7, ncol=3)
    figure.tight_layout()
    save_figure(figure, out / "session.png", dpi=110)
    return True


def _first_angle(config: dict, estimates: pd.DataFrame) -> str | None:
    """The column stem of a trial's first angle among its coordinates: ``<name>_deg``
    (degrees) for a named one, else the parameter's own (radians); None if none."""
    for coordinate in config.get("coordinates", []):
        if not coordinate.get("is_angle"):
            continue
        name = coordinate["column"]
        for stem in (f"{name}_deg", name):
            if f"{stem}_ls" in estimates:
                return stem
    return None
