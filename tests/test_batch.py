"""``bayesik batch``: manifests, the session table, engines that agree, faults, resume."""

import os
import pathlib
import shutil
import signal
import socket
import threading
import time
import types
import warnings

import numpy as np
import pandas as pd
import pytest

from bayesik import batch
from bayesik.batch import session as sessions
from bayesik.cli import main
from bayesik.io import BadInput, OutputFolderError
from bayesik.io.output import folder_lock, lock_path

EXAMPLES = pathlib.Path(__file__).parents[1] / "examples"
WALK = pathlib.Path(__file__).parent / "data" / "opensim-core" / "subject01_walk1.trc"


def write_session_files(folder: pathlib.Path) -> pathlib.Path:
    """Two trials of the 2-link example (one split into parts of 50 frames), the real
    thigh cluster of OpenSim's walk, and a trial whose marker file is bad."""
    for name in ("chain2.toml", "chain2_markers.csv", "lab/thigh_cluster.toml"):
        shutil.copy(EXAMPLES / name, folder / pathlib.Path(name).name)
    shutil.copy(WALK, folder / "walk.trc")
    markers = pd.read_csv(folder / "chain2_markers.csv")
    markers.iloc[:60].to_csv(folder / "short.csv", index=False)
    markers.iloc[:3, :-1].to_csv(folder / "bad.csv", index=False)  # a column short
    manifest = folder / "session.csv"
    manifest.write_text(
        "trial,markers,model,units,seed,bayes_every\n"
        "swing,chain2_markers.csv,chain2.toml,mm,0,10\n"
        "short,short.csv,chain2.toml,mm,7,\n"
        "thigh,walk.trc,thigh_cluster.toml,,,10\n"
        "broken,bad.csv,chain2.toml,mm,,\n"
    )
    return manifest


@pytest.fixture()
def session_files(tmp_path):
    return write_session_files(tmp_path)


def run(manifest, out, **kwargs):
    options = batch.SessionOptions(task_frames=kwargs.pop("task_frames", 50))
    return batch.run_session(batch.read_manifest(manifest), out, options, **kwargs)


# ----------------------------------------------------------------------------- manifests


def test_a_manifest_names_its_trials_files_and_options(session_files):
    trials = batch.read_manifest(session_files)
    assert [t.name for t in trials] == ["swing", "short", "thigh", "broken"]
    assert trials[0].markers == session_files.parent / "chain2_markers.csv"
    assert trials[0].options == {"units": "mm", "seed": 0, "bayes_every": 10}
    assert trials[2].options == {"bayes_every": 10}


@pytest.mark.parametrize(
    "text, message",
    [
        ("trial,markers\nx,short.csv\n", "no column 'model'"),
        ("trial,markers,model,colour\nx,short.csv,chain2.toml,red\n", "unknown column 'colour'"),
        ("trial,markers,model\nx,short.csv,chain2.toml\nX,short.csv,chain2.toml\n", "twice"),
        ("trial,markers,model\n../up,short.csv,chain2.toml\n", "not a folder name"),
        ("trial,markers,model\nx,missing.csv,chain2.toml\n", "is not a file"),
        ("trial,markers,model,seed\nx,short.csv,chain2.toml,1.5\n", "not an integer"),
        ("trial,markers,model\nx,short.csv\n", "cells"),
        ("trial,markers,model\n", "no trials"),
    ],
)
def test_a_bad_manifest_is_refused_in_one_line_before_any_trial_runs(session_files, text, message):
    session_files.write_text(text)
    with pytest.raises(BadInput) as raised:
        batch.read_manifest(session_files)
    assert message in str(raised.value) and "\n" not in str(raised.value)


def test_a_glob_makes_one_trial_per_file(session_files):
    folder = session_files.parent
    trials = batch.trials_from_glob(str(folder / "*.csv"), folder / "chain2.toml")
    assert [t.name for t in trials] == ["bad", "chain2_markers", "session", "short"]
    with pytest.raises(BadInput, match="no marker file"):
        batch.trials_from_glob(str(folder / "*.nothing"), folder / "chain2.toml")


# ----------------------------------------------------------------------------- a session


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The session run serially once for the module (read, never changed, by its tests)."""
    folder = tmp_path_factory.mktemp("session")
    manifest = write_session_files(folder)
    out = folder / "serial"
    return types.SimpleNamespace(
        manifest=manifest, out=out, table=run(manifest, out, workers=0).table
    )


def test_a_serial_session_fits_every_trial_and_reports_the_one_that_fails(serial):
    table = serial.table
    assert list(table.columns) == list(sessions.SESSION_COLUMNS)
    assert list(table["trial"]) == ["swing", "short", "thigh", "broken"]
    assert list(table["status"]) == ["ok", "ok", "ok", "failed"]
    assert list(table["parts"][:3]) == [4, 2, 4]  # 200, 60 and 151 frames in parts of 50
    error = table.loc[3, "error"]
    assert "bad.csv: no column 'shank4_y'" in error and "\n" not in error
    out = serial.out
    on_disk = pd.read_csv(out / "session.csv")
    assert list(on_disk["status"]) == list(table["status"])
    assert (out / "session.png").is_file()
    for trial in ("swing", "short", "thigh"):
        files = {p.name for p in (out / "trials" / trial).iterdir()}
        assert {"estimates.csv", "config.json", "posterior.nc", "ik.mot"} <= files
    assert not (out / "trials" / "broken").exists()
    assert sorted(p.name for p in (out / "trials").iterdir()) == ["short", "swing", "thigh"]
    assert not lock_path(out).exists()


def test_a_session_trial_equals_bayesik_fit_of_it(serial, tmp_path):
    folder = serial.manifest.parent
    argv = ["fit", "--model", str(folder / "chain2.toml"), "--markers", str(folder / "short.csv")]
    argv += ["--units", "mm", "--seed", "7", "--out", str(tmp_path / "fit"), "--quiet"]
    assert main(argv) == 0
    one = pd.read_csv(tmp_path / "fit" / "estimates.csv")
    pd.testing.assert_frame_equal(one, _estimates(serial.out, "short"), check_exact=True)
    import arviz as az

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        alone = az.from_netcdf(tmp_path / "fit" / "posterior.nc")
    in_session = _posterior(serial.out, "short")
    for group in ("posterior", "sample_stats", "observed_data"):
        assert alone[group].equals(in_session[group]), group


def test_resume_skips_finished_trials_and_clears_what_a_killed_run_left(serial, tmp_path):
    out = tmp_path / "serial"
    shutil.copytree(serial.out, out)
    session_files = serial.manifest
    leftover = out / "trials" / f"{sessions.PARTS_PREFIX}swing"
    leftover.mkdir()
    shutil.rmtree(out / "trials" / "short")  # as if the run had stopped before it
    with pytest.raises(OutputFolderError, match="--resume"):
        run(session_files, out, workers=0)
    resumed = run(session_files, out, workers=0, resume=True)
    assert list(resumed.table["status"]) == ["ok (earlier run)", "ok", "ok (earlier run)", "failed"]
    assert not leftover.exists()
    before = serial.table.set_index("trial")
    after = resumed.table.set_index("trial")
    done = ["swing", "short", "thigh"]
    for column in ("frames", "frames_ok", "flags"):
        assert list(after.loc[done, column]) == list(before.loc[done, column])
    # an earlier run's row is read back from its estimates.csv, written to 10 digits
    np.testing.assert_allclose(
        after.loc[done, "sigma_ls_median_mm"].astype(float),
        before.loc[done, "sigma_ls_median_mm"].astype(float),
        rtol=1e-9,
    )


def test_a_second_run_into_a_folder_in_use_is_refused(tmp_path):
    out = tmp_path / "busy"
    host = socket.gethostname()
    with folder_lock(out, "batch"):
        with pytest.raises(OutputFolderError, match=f"{host}:{os.getpid()}"):
            with folder_lock(out, "batch"):
                pass
    assert not lock_path(out).exists()
    # a lock left by a process of this host that is gone is taken over
    lock_path(out).write_text(f"{host}:999999999")
    with folder_lock(out, "batch"):
        assert lock_path(out).read_text() == f"{host}:{os.getpid()}"
    # one of another host (or unreadable) cannot be checked from here: refused
    lock_path(out).write_text("elsewhere:1")
    with pytest.raises(OutputFolderError, match="elsewhere:1"):
        with folder_lock(out, "batch"):
            pass


def test_cli_batch_exit_code_and_usage(session_files, tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["batch", "--manifest", str(session_files), "--out", str(out), "--workers", "0"]
    assert main([*argv, "--quiet", "--ls-only"]) == 3  # one trial failed
    assert main(["batch", "--markers", "*.csv", "--out", str(out)]) == 2
    assert "needs --model" in capsys.readouterr().err


# ----------------------------------------------------------------------------- on Dask


def _estimates(out, trial):
    return pd.read_csv(out / "trials" / trial / "estimates.csv")


def _posterior(out, trial):
    import arviz as az

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        return az.from_netcdf(out / "trials" / trial / "posterior.nc")


@pytest.mark.slow
def test_a_local_cluster_gives_the_serial_estimates_and_survives_a_killed_worker(
    serial, session_files, tmp_path
):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "dask"
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, env=sessions.WORKER_ENV, dashboard_address=":0"
    )
    client = distributed.Client(cluster)
    try:
        done = {}

        def session():
            # parts of 70 frames here, of 50 in the serial run
            done["result"] = run(
                session_files, out, scheduler=cluster.scheduler_address, task_frames=70
            )

        thread = threading.Thread(target=session)
        thread.start()
        killed = None
        deadline = time.monotonic() + 120
        while killed is None and thread.is_alive() and time.monotonic() < deadline:
            for worker, keys in client.processing().items():
                swing = [key for key in keys if key.startswith("part-swing-")]
                if swing:
                    pid = client.run(os.getpid, workers=[worker])[worker]
                    time.sleep(0.5)  # into the part
                    os.kill(pid, signal.SIGKILL)
                    killed = swing[0]
                    break
            time.sleep(0.05)
        thread.join(timeout=600)
        assert killed is not None, "never saw a part of the trial running"
        # the scheduler ran the killed task again, elsewhere
        story = cluster.scheduler.story(killed)
        assert sum(1 for entry in story if entry[2] == "processing") >= 2, story
        result = done["result"]

        # a task whose worker dies every time (here: at once, and no retries allowed)
        def die_on_short():
            import bayesik.batch.session as module

            original = module.fit_trial_part

            def dying(plan, index):
                if plan.trial.name == "short":
                    os._exit(1)
                return original(plan, index)

            module.fit_trial_part = dying

        cluster.scheduler.allowed_failures = 0
        client.run(die_on_short)
        lines = session_files.read_text().splitlines()
        smaller = session_files.with_name("smaller.csv")  # short, and thigh beside it
        smaller.write_text("\n".join([lines[0], lines[2], lines[3]]) + "\n")
        second = run(
            smaller, tmp_path / "dask2", scheduler=cluster.scheduler_address, task_frames=40
        )
    finally:
        client.close()
        cluster.close()
    assert list(result.table["status"]) == ["ok", "ok", "ok", "failed"]
    for trial in ("swing", "short", "thigh"):
        pd.testing.assert_frame_equal(
            _estimates(serial.out, trial), _estimates(out, trial), check_exact=True
        )
        a, b = _posterior(serial.out, trial), _posterior(out, trial)
        for group in ("posterior", "sample_stats", "observed_data"):
            assert a[group].equals(b[group]), (trial, group)
    assert not any(p.name.startswith(".") for p in (out / "trials").iterdir())
    assert np.isfinite(result.table.loc[:2, "peak_memory_mb"].astype(float)).all()
    table = second.table.set_index("trial")
    assert table.loc["short", "status"] == "failed"
    assert table.loc["short", "error"].startswith("its worker died each time")
    # with no retries allowed, a task that shared the dying worker fails the same way
    for trial in ("thigh",):
        row = table.loc[trial]
        assert row["status"] == "ok" or row["error"].startswith("its worker died each time")
        assert (row["status"] == "ok") == (tmp_path / "dask2" / "trials" / trial).is_dir()
    assert not (tmp_path / "dask2" / "trials" / "short").exists()
    trials = tmp_path / "dask2" / "trials"  # absent if every trial failed
    assert not trials.exists() or not any(p.name.startswith(".") for p in trials.iterdir())


def test_a_manifest_with_bom_and_crlf_and_a_calibrated_trial(tmp_path):
    lab = pathlib.Path(__file__).parent / "data" / "opensim-core"
    template = EXAMPLES / "lab" / "leg_template.toml"
    manifest = tmp_path / "m.csv"
    row = f"walk,{lab / 'subject01_walk1.trc'},{lab / 'subject01_static.trc'},{template}"
    manifest.write_bytes(b"\xef\xbb\xbftrial,markers,static,template\r\n" + row.encode() + b"\r\n")
    (trial,) = batch.read_manifest(manifest)
    assert trial.model is None and trial.static.name == "subject01_static.trc"
    options = batch.SessionOptions(ls_only=True)
    result = batch.run_session([trial], tmp_path / "out", options, workers=0)
    assert list(result.table["status"]) == ["ok"], result.table["error"].tolist()
    calibrated = tmp_path / "out" / "models" / "walk.toml"
    assert calibrated.is_file()
    config = (tmp_path / "out" / "trials" / "walk" / "config.json").read_text()
    assert str(calibrated) in config
    assert not (tmp_path / "out" / "trials" / "walk" / "posterior.nc").exists()  # ls_only


def test_resume_refits_a_trial_whose_files_are_unreadable(session_files, tmp_path):
    trials = batch.read_manifest(session_files)[1:2]  # "short"
    out = tmp_path / "out"
    options = batch.SessionOptions(ls_only=True)
    batch.run_session(trials, out, options, workers=0)
    (out / "trials" / "short" / "config.json").write_text("{ not json")
    again = batch.run_session(trials, out, options, workers=0, resume=True)
    assert list(again.table["status"]) == ["ok"]  # fitted again, not "earlier run"


def test_a_glob_refuses_two_files_that_would_share_a_folder(tmp_path):
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "walk.csv").write_text("x\n")
    with pytest.raises(BadInput, match="named twice"):
        batch.trials_from_glob(str(tmp_path / "*" / "walk.csv"), EXAMPLES / "chain2.toml")


def test_a_manifest_option_out_of_range_is_refused(session_files):
    session_files.write_text("trial,markers,model,bayes_every\nx,short.csv,chain2.toml,-1\n")
    with pytest.raises(BadInput, match="0 or more"):
        batch.read_manifest(session_files)
