"""Run a Monte Carlo study in chunks, resumably, and write its tidy tables.

A study is one model under one configuration. Its simulations are processed
in chunks of :data:`CHUNK_SIZE`; each chunk is simulated, estimated (every LS
method, then B-IK), scored and written to its own CSV files in
``out_dir/chunks`` atomically. Simulation ``i`` draws from its own random
stream and B-IK keys its pose by ``i``, so a chunk's numbers do not depend on
how the study is cut into chunks, and ``resume=True`` (skip the chunks already
written) ends with the same estimates as an uninterrupted run. Durations are
wall times and differ from run to run.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

import numpy as np

from bayesik import __version__, ls
from bayesik.io.errors import OutputFolderError
from bayesik.io.output import output_folder, remove_stale_temporaries, write_json_atomic
from bayesik.io.tables import concatenate_csv, read_csv, write_csv_atomic, write_table
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.simulate import DESIGNS, simulate
from bayesik.study.configs import StudyConfig, config_by_name
from bayesik.study.estimate import run_bayes, run_ls
from bayesik.study.tables import table1, table2
from bayesik.study.tidy import estimate_rows, pose_rows

CHUNK_SIZE = 100
"""Simulations per chunk (a resumed study loses at most one chunk's work)."""

CHUNK_FOLDER = "chunks"
MANIFEST = "manifest.json"


ORACLE_ROLES = {
    "init": "OracleStart: the start of ls and ls-bfgs",
    "oracle_noise": "OracleNoise: the B-IK noise prior",
    "oracle_pose": "OraclePose: the B-IK pose prior",
}
"""What each oracle a configuration builds is for, as ``config.json`` says it."""


class ResumeMismatchError(OutputFolderError):
    """``resume`` in a folder that holds another study (other model, seed, ...)."""


def model_stream(model_name: str) -> int:
    """The random stream of a model: its index in :data:`MODEL_NAMES` (independent models)."""
    return MODEL_NAMES.index(model_name)


def sampler_seed(seed: int, stream: int) -> int:
    """The B-IK seed of a study: its own stream, apart from the simulations' streams."""
    state = np.random.SeedSequence(seed, spawn_key=(stream, 0, 1)).generate_state(1)
    return int(state[0] & 0x7FFFFFFF)


def chunk_ranges(n: int, chunk_size: int = CHUNK_SIZE) -> list[tuple[int, int]]:
    """``[start, stop)`` of each chunk of ``n`` simulations.

    Examples
    --------
    >>> chunk_ranges(250)
    [(0, 100), (100, 200), (200, 250)]
    """
    if n <= 0 or chunk_size <= 0:
        raise ValueError(f"need n > 0 and chunk_size > 0, got {n} and {chunk_size}")
    return [(start, min(start + chunk_size, n)) for start in range(0, n, chunk_size)]


def estimate_all(
    obs, truth, config: StudyConfig, seed: int, stream: int
) -> tuple[dict, dict[str, float]]:
    """Every LS method of the model, then ``bayes``, on ``obs`` under ``config``.

    ``truth`` reaches the estimators only as the oracles ``config`` names
    (:func:`~bayesik.study.estimate.run_ls`, :func:`~bayesik.study.estimate.run_bayes`);
    under ``truth-blind`` the result does not depend on it at all.

    Returns
    -------
    results : dict of str to LSResult or Posterior
    wall_s : dict of str to float
        Wall time of each method's call on the whole batch, as the study
        measured it (s): for ``bayes`` it includes any compile time.
    """
    results, wall_s = {}, {}
    for method in ls.METHODS[obs.model.kind]:
        start = time.perf_counter()
        results.update(run_ls(obs, truth, config, methods=(method,)))
        wall_s[method] = time.perf_counter() - start
    start = time.perf_counter()
    results["bayes"] = run_bayes(obs, truth, config, results, seed=sampler_seed(seed, stream))
    wall_s["bayes"] = time.perf_counter() - start
    return results, wall_s


def estimate_batch(model_name: str, config: StudyConfig, sims, seed: int):
    """Simulate simulations ``sims`` of a study and run every estimator on them.

    Returns
    -------
    truth : Truth
    results : dict of str to LSResult or Posterior
    wall_s : dict of str to float
    """
    stream = model_stream(model_name)
    truth, obs = simulate(model_by_name(model_name), config.design, sims, seed=seed, stream=stream)
    return (truth, *estimate_all(obs, truth, config, seed, stream))


def run_chunk(model_name: str, config: StudyConfig, sims, seed: int):
    """The ``estimates.csv`` and ``poses.csv`` rows of simulations ``sims``."""
    truth, results, wall_s = estimate_batch(model_name, config, sims, seed)
    return (
        estimate_rows(config.name, model_name, truth, results),
        pose_rows(config.name, model_name, truth, results, wall_s),
    )


def study_settings(model_name: str, config: StudyConfig, seed: int) -> dict:
    """What fixes a study's numbers; a resumed study must match it."""
    from bayesik.bayes.priors import Vague

    return {
        "model": model_name,
        "config": config.name,
        "seed": seed,
        "design": config.design,
        "stream": model_stream(model_name),
        "package_version": __version__,
        # the vague prior's definition: chunks fitted under another are not resumed
        **({"vague_prior": Vague().statement()} if config.prior == "vague" else {}),
    }


def study_record(
    model_name: str, config: StudyConfig, n: int, seed: int, chunk_size: int = CHUNK_SIZE
) -> dict:
    """The ``config.json`` of a study: its configuration, design and sizes."""
    design = DESIGNS[config.design]
    model = model_by_name(model_name)
    return {
        **study_settings(model_name, config, seed),
        "n": n,
        "study_config": config.to_dict(),
        "design_values": {
            "sigma_range_m": design.sigma_range_m,
            "angle_range_rad": design.angle_range_rad,
            "r_true_m": design.r_true_m,
            "dphi_range_rad": design.dphi_range_rad,
            "cor_true_m": design.cor_true_m,
            "phi0_rad": design.phi0_rad,
        },
        "methods": [*ls.METHODS[model.kind], "bayes"],
        "bayes_centre": config.centre_method(model.kind),
        "oracles_built": [ORACLE_ROLES[keyword] for keyword in config.oracles()],
        "subset": "none: every method runs on every simulation",
        "chunk_size": chunk_size,
        "duration_s": "per pose: the batch's wall time divided by its size, as each "
        "estimator reports it; B-IK's excludes its one-off compile time (poses.csv: "
        "compile_s). poses.csv: wall_s is the study's own clock around each call.",
        "intervals": "95%: bayes equal-tailed credible; ls Laplace (estimate +- 1.96 sd)",
    }


def _chunk_paths(chunk_dir: Path, start: int, stop: int) -> tuple[Path, Path]:
    stem = f"sims-{start:06d}-{stop - 1:06d}"
    return chunk_dir / f"{stem}.estimates.csv", chunk_dir / f"{stem}.poses.csv"


def _prepare_chunks(chunk_dir: Path, settings: dict, resume: bool) -> None:
    chunk_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(chunk_dir)
    manifest = chunk_dir / MANIFEST
    if resume and manifest.exists():
        try:
            written = json.loads(manifest.read_text())
        except (OSError, ValueError):  # cut short by a kill, or edited
            raise ResumeMismatchError(
                f"cannot resume in {chunk_dir.parent}: its record of the study "
                f"({manifest.name}) is unreadable; run it without resuming to start again"
            ) from None
        if written != settings:
            keys = settings.keys() | written.keys()
            differ = sorted(k for k in keys if settings.get(k) != written.get(k))
            raise ResumeMismatchError(
                f"cannot resume in {chunk_dir.parent}: it holds a study with other "
                f"{', '.join(differ)}; run it without resuming to start again"
            )
        return
    for old in chunk_dir.glob("sims-*.csv"):
        old.unlink()
    write_json_atomic(settings, manifest)


@contextlib.contextmanager
def _progress_bar(progress, total: int, description: str):
    """A new tqdm bar on stderr (``progress`` True/False), or ``progress`` itself if it is one."""
    if not isinstance(progress, bool):
        progress.set_description(description)
        yield progress
        return
    from tqdm.auto import tqdm

    with tqdm(total=total, desc=description, unit="sim", disable=not progress) as bar:
        yield bar


def run_study(
    model_name: str,
    config_name: str,
    n: int,
    seed: int,
    out_dir: Path | str,
    resume: bool = False,
    progress=True,
    chunk_size: int = CHUNK_SIZE,
    overwrite: bool = False,
) -> dict[str, Path]:
    """Run one study and write its files in ``out_dir``.

    Parameters
    ----------
    model_name : str
        One of :data:`bayesik.models.MODEL_NAMES`.
    config_name : str
        One of :data:`bayesik.study.configs.CONFIG_NAMES`.
    n : int
        Number of simulations (> 0).
    seed : int
        Study seed; each model draws from its own stream of it.
    out_dir : path
        Gets ``estimates.csv``, ``poses.csv``, ``table1.csv``, ``table2.csv``
        (+ ``.md``), ``config.json``, and the chunk files in ``chunks/``.
    resume : bool
        Keep the chunks a previous (killed) run of the same study wrote.
    progress : bool or tqdm
        A progress bar on stderr; or a bar to advance (shared by several studies).
    chunk_size : int
        Simulations per chunk; the estimates do not depend on it.
    overwrite : bool
        Empty ``out_dir`` first if it holds files; without it (or ``resume``)
        such a folder is refused.

    Returns
    -------
    dict of str to Path
        The files written, by name.
    """
    model_by_name(model_name)  # refuses an unknown model before anything is written
    config = config_by_name(config_name)
    ranges = chunk_ranges(n, chunk_size)
    with output_folder(out_dir, overwrite=overwrite, resume=resume) as out:
        chunk_dir = out / CHUNK_FOLDER
        _prepare_chunks(chunk_dir, study_settings(model_name, config, seed), resume)

        with _progress_bar(progress, n, f"{config.name} {model_name}") as bar:
            for start, stop in ranges:
                estimates_path, poses_path = _chunk_paths(chunk_dir, start, stop)
                if not (resume and estimates_path.exists() and poses_path.exists()):
                    estimates, poses = run_chunk(model_name, config, np.arange(start, stop), seed)
                    write_csv_atomic(poses, poses_path)
                    write_csv_atomic(estimates, estimates_path)
                bar.update(stop - start)

        written = {
            "estimates": concatenate_csv(
                [_chunk_paths(chunk_dir, *r)[0] for r in ranges], out / "estimates.csv"
            ),
            "poses": concatenate_csv(
                [_chunk_paths(chunk_dir, *r)[1] for r in ranges], out / "poses.csv"
            ),
        }
        estimates = read_csv(written["estimates"])
        poses = read_csv(written["poses"])
        written["table1"] = write_table(table1(estimates, poses), out / "table1.csv")
        written["table2"] = write_table(table2(estimates, poses), out / "table2.csv")
        written["config"] = write_json_atomic(
            study_record(model_name, config, n, seed, chunk_size), out / "config.json"
        )
        return written


__all__ = [
    "CHUNK_SIZE",
    "ResumeMismatchError",
    "chunk_ranges",
    "estimate_all",
    "estimate_batch",
    "run_study",
]
