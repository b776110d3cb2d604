"""Every model under every configuration: the studies behind the paper's tables and figures."""

from __future__ import annotations

from pathlib import Path

from bayesik import __version__
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.study import files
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
) -> dict[str, Path]:
    """Run every (config, model) study and join their tidy tables in ``out_dir``.

    Each study writes its own files in ``out_dir/studies/<config>/<model>/``
    (see :func:`~bayesik.study.runner.run_study`); ``out_dir`` gets the joined
    ``estimates.csv`` and ``poses.csv`` and a ``config.json`` recording every
    study. The report (:func:`bayesik.report.write_report`) is drawn from
    these.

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
    out = files.prepare_output_folder(out_dir)
    studies = [(config, model) for config in configs for model in models]
    from tqdm.auto import tqdm

    with tqdm(total=n * len(studies), unit="sim", disable=not progress) as bar:
        for config, model in studies:
            run_study(
                model,
                config,
                n,
                seed,
                study_folder(out, config, model),
                resume=resume,
                progress=bar,
                chunk_size=chunk_size,
            )
    written = {
        name: files.concatenate_csv(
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
    written["config"] = files.write_json_atomic(record, out / "config.json")
    return written
