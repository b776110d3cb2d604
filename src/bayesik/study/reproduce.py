"""Every model under every configuration: the studies behind the paper's tables and figures."""

from __future__ import annotations

import multiprocessing
import os
import queue
import time
from concurrent import futures
from pathlib import Path

from bayesik import __version__
from bayesik.io.output import output_folder, remove_stale_temporaries, write_json_atomic
from bayesik.io.tables import concatenate_csv
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.study.configs import CONFIG_NAMES, config_by_name
from bayesik.study.runner import CHUNK_SIZE, run_study, study_record

STUDY_FOLDER = "studies"


def study_folder(out_dir: Path | str, config: str, model: str) -> Path:
    """Where :func:`run_reproduction` keeps the files of one study."""
    return Path(out_dir) / STUDY_FOLDER / config / model


def run_reproduction(
    out_dir: Path | str,
    n: int = 1000,
    seed: int = 0,
    configs: tuple[str, ...] = CONFIG_NAMES,
    models: tuple[str, ...] = MODEL_NAMES,
    resume: bool = False,
    progress: bool = True,
    chunk_size: int = CHUNK_SIZE,
    workers: int | None = None,
    overwrite: bool = False,
    rotation3d_configs: tuple[str, ...] = (),
    limb3d: bool = False,
) -> dict[str, Path]:
    """Run every (config, model) study and join their tidy tables in ``out_dir``.

    ``rotation3d_configs``: the configurations of the 3D study
    (:mod:`bayesik.study.rotation3d`) to run after the planar ones, its files
    written beside theirs (``errors3d.csv``, ``table3d.csv``, ...), ``n``
    simulations per noise level. ``limb3d``: the 3D lower-limb study
    (:mod:`bayesik.study.limb3d`) too, ``n`` simulations (``limb3d_table.csv``, ...).

    Each study writes its own files in ``out_dir/studies/<config>/<model>/``
    (see :func:`~bayesik.study.runner.run_study`); ``out_dir`` gets the joined
    ``estimates.csv`` and ``poses.csv`` and a ``config.json`` recording every
    study. The report (:func:`bayesik.report.write_report`) is drawn from
    these.

    A folder that holds files is refused unless ``resume`` (the same run,
    continued) or ``overwrite`` (emptied first).

    ``workers`` studies run at once, each in its own process (default: one
    per CPU core, at most 2; 1 runs them here, one after another). The
    estimates do not depend on it: every simulation has its own random
    stream. The measured durations do, a little: with two workers both cores
    are busy.

    Returns
    -------
    dict of str to Path
    """
    for name in configs:
        config_by_name(name)
    for name in models:
        model_by_name(name)
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    with output_folder(out_dir, overwrite=overwrite, resume=resume) as out:
        remove_stale_temporaries(out)  # a killed run's half-written figures (.fig6.*.tmp.png)
        studies = [(config, model) for config in configs for model in models]
        from tqdm.auto import tqdm

        workers = min(os.cpu_count() or 1, 2) if workers is None else workers
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        jobs = [
            (model, config, n, seed, study_folder(out, config, model), resume, chunk_size)
            for config, model in studies
        ]
        with tqdm(total=n * len(studies), unit="sim", disable=not progress) as bar:
            if workers == 1 or len(jobs) == 1:
                for job in jobs:
                    _run_job(job, bar)
            else:
                # the slowest studies (the leak's NUTS resampling) first, so the
                # workers finish together
                jobs.sort(key=lambda job: job[1] != "published-2019")
                _run_in_processes(jobs, min(workers, len(jobs)), bar)
        written = {
            name: concatenate_csv(
                [study_folder(out, c, m) / f"{name}.csv" for c, m in studies], out / f"{name}.csv"
            )
            for name in ("estimates", "poses")
        }
        record = {
            "command": "reproduce",
            "n": n,
            "seed": seed,
            "configs": list(configs),
            "models": list(models),
            "package_version": __version__,
            "chunk_size": chunk_size,
            "studies": {
                f"{c}/{m}": {
                    "folder": str(study_folder(Path("."), c, m)),
                    **study_record(m, config_by_name(c), n, seed, chunk_size),
                }
                for c, m in studies
            },
        }
        if rotation3d_configs:
            from bayesik.study import rotation3d

            written.update(
                rotation3d.write_rotation3d_files(
                    out, rotation3d_configs, n, seed, progress=progress
                )
            )
            record["rotation3d_configs"] = list(rotation3d_configs)
        if limb3d:
            from bayesik.study.limb3d import run_limb3d_study

            limb = run_limb3d_study(out, n=n, seed=seed, progress=progress)
            written.update({f"limb3d_{name}": path for name, path in limb.items()})
            record["limb3d"] = {"n": n, "seed": seed}
        written["config"] = write_json_atomic(record, out / "config.json")
        return written


def _run_job(job, progress) -> None:
    model, config, n, seed, folder, resume, chunk_size = job
    run_study(
        model, config, n, seed, folder, resume=resume, progress=progress, chunk_size=chunk_size
    )


class _QueueBar:
    """Stands in for a tqdm bar in a worker: sends each advance to the parent's bar."""

    def __init__(self, counts):
        self.counts = counts

    def set_description(self, description: str) -> None:
        self.counts.put(("description", description))

    def update(self, k: int) -> None:
        self.counts.put(("update", k))


def _run_job_in_worker(job, counts) -> None:
    _run_job(job, _QueueBar(counts))


PARENT_POLL_S = 1.0
"""How often a worker checks that the run that started it is still there (s)."""


def die_with_parent(parent: int) -> None:
    """Worker initializer: end this process when ``parent`` (the run) is gone, so that
    killing ``reproduce`` does not leave its workers running on. Linux is asked to
    send SIGTERM at the parent's death (``PR_SET_PDEATHSIG``); elsewhere, and as a
    second guard, a thread checks every :data:`PARENT_POLL_S` seconds."""
    import signal
    import threading

    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="die-with-parent").start()


def _run_in_processes(jobs, workers: int, bar) -> None:
    """Run ``jobs`` on ``workers`` fresh processes, advancing ``bar`` as their chunks finish.

    A failed study stops the run: the studies not started are cancelled and
    the error is raised here (finished chunks stay on disk, to resume from).
    """
    context = multiprocessing.get_context("spawn")  # no fork of a process running JAX
    with context.Manager() as manager:
        counts = manager.Queue()
        with futures.ProcessPoolExecutor(
            workers, mp_context=context, initializer=die_with_parent, initargs=(os.getpid(),)
        ) as pool:
            pending = {pool.submit(_run_job_in_worker, job, counts) for job in jobs}
            try:
                while pending:
                    done, pending = futures.wait(pending, timeout=0.5)
                    _drain(counts, bar)
                    for future in done:
                        future.result()
            except BaseException:
                for future in pending:
                    future.cancel()
                raise
            finally:
                _drain(counts, bar)


def _drain(counts, bar) -> None:
    while True:
        try:
            kind, value = counts.get_nowait()
        except queue.Empty:
            return
        if kind == "update":
            bar.update(value)
        else:
            bar.set_description(value)
