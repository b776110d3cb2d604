"""Hostile inputs and environments: every failure one line, the right exit code,
nothing half-written; and a seeded fuzz of the model and marker files."""

import contextlib
import errno
import io as stdio
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from bayesik.cli import main

EXAMPLES = pathlib.Path(__file__).parents[1] / "examples"
MODEL = EXAMPLES / "chain2.toml"
MARKERS = EXAMPLES / "chain2_markers.csv"
CLI = [sys.executable, "-c", "from bayesik.cli import console_main; console_main()"]
"""The installed command's entry point, in a child process."""


def run_cli(argv) -> tuple[int, str]:
    err = stdio.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(stdio.StringIO()):
        code = main([str(a) for a in argv])
    return code, err.getvalue()


def one_line(text: str) -> bool:
    return text.count("\n") == 1 and text.endswith("\n") and "Traceback" not in text


@pytest.fixture()
def small_markers(tmp_path) -> pathlib.Path:
    lines = MARKERS.read_text().splitlines()
    path = tmp_path / "small.csv"
    path.write_text("\n".join(lines[:11]) + "\n")
    return path


def fit_argv(model, markers, out, *more):
    return ["fit", "--model", model, "--markers", markers, "--units", "mm", "--out", out, *more]


# ----------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    "argv, message",
    [
        (["demo", "--seed", "-1"], "must be 0 to 4294967295"),
        (["demo", "--seed", str(2**63)], "must be 0 to 4294967295"),
        (["demo", "--n", "1e9"], "expected a whole number"),
        (["demo", "--n", "10000000"], "must be 1 to 1000000"),
        (["study", "--model", "chain1", "--n", "1000000000", "--out", "x"], "1 to 100000"),
        (
            [
                "fit",
                "--model",
                MODEL,
                "--markers",
                MARKERS,
                "--out",
                "o",
                "--bayes-every",
                str(2**70),
            ],
            "must be 0 to 2147483647",
        ),  # fmt: skip
        (["fit", "--model", MODEL, "--markers", MARKERS, "--out", ""], "an empty path"),
    ],
)
def test_an_argument_out_of_its_stated_range_is_one_line_and_exit_2(argv, message):
    code, err = run_cli(argv)
    assert code == 2 and one_line(err) and message in err, err


def test_an_unexpected_error_is_one_line_exit_1_and_its_traceback_only_under_debug(
    monkeypatch, small_markers, tmp_path
):
    import bayesik.recording

    def broken(*args, **kwargs):
        raise RuntimeError("a bug\nwith a second line")

    monkeypatch.setattr(bayesik.recording, "write_fit", broken)
    code, err = run_cli(fit_argv(MODEL, small_markers, tmp_path / "o", "--ls-only"))
    assert code == 1 and one_line(err)
    assert "internal error, RuntimeError: a bug" in err and "--debug" in err
    with pytest.raises(RuntimeError, match="a bug"):
        main([*map(str, fit_argv(MODEL, small_markers, tmp_path / "o", "--ls-only")), "--debug"])


@pytest.mark.parametrize(
    "code_, expected",
    [(errno.ENOSPC, "No space left on device"), (errno.ENAMETOOLONG, "File name too long")],
)
def test_a_file_system_that_refuses_is_one_line_exit_2(
    monkeypatch, small_markers, tmp_path, code_, expected
):
    import bayesik.recording

    def refuse(*args, **kwargs):
        raise OSError(code_, os.strerror(code_), str(tmp_path / "o"))

    monkeypatch.setattr(bayesik.recording, "write_fit", refuse)
    code, err = run_cli(fit_argv(MODEL, small_markers, tmp_path / "o", "--ls-only"))
    assert code == 2 and one_line(err) and expected in err, err


# ----------------------------------------------------------------------------- files


def test_a_pipe_or_a_device_as_input_is_refused_not_waited_on(tmp_path, small_markers):
    fifo = tmp_path / "model.toml"
    os.mkfifo(fifo)
    for model, markers in ((fifo, small_markers), (MODEL, "/dev/zero")):
        # in a child process: were the pipe opened, the test would hang, not fail
        result = subprocess.run(
            [*CLI, *map(str, fit_argv(model, markers, tmp_path / "o"))],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert result.returncode == 2, result.stderr
        assert one_line(result.stderr) and "not a regular file" in result.stderr
    assert not (tmp_path / "o").exists()


def test_a_model_nested_too_deeply_is_one_line(tmp_path, small_markers):
    model = tmp_path / "deep.toml"
    model.write_text('kind = "chain"\nx = ' + "[" * 5000 + "]" * 5000 + "\n")
    code, err = run_cli(fit_argv(model, small_markers, tmp_path / "o"))
    assert code == 2 and one_line(err) and "tables nested too deeply" in err, err


@pytest.mark.parametrize("first, second", [("thigh1_x", "thigh1_X"), ("time", "Time")])
def test_columns_that_differ_only_in_case_are_refused(tmp_path, small_markers, first, second):
    lines = small_markers.read_text().splitlines()
    header = lines[0].split(",")
    if first == "time":
        header = ["time", *header[1:]]
    header.append(second)
    body = [line + "," + line.split(",")[1] for line in lines[1:]]
    path = tmp_path / "cased.csv"
    path.write_text("\n".join([",".join(header), *body]) + "\n")
    code, err = run_cli(fit_argv(MODEL, path, tmp_path / "o"))
    assert code == 2 and one_line(err) and "differ only in case" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("cell", ["1e308", "-1.7e308", "2e12"])
def test_a_coordinate_too_far_to_be_a_position_is_refused(tmp_path, small_markers, cell):
    lines = small_markers.read_text().splitlines()
    cells = lines[3].split(",")
    cells[2] = cell  # in mm: 2e12 mm is 2e9 m
    lines[3] = ",".join(cells)
    path = tmp_path / "far.csv"
    path.write_text("\n".join(lines) + "\n")
    code, err = run_cli(fit_argv(MODEL, path, tmp_path / "o"))
    assert code == 2 and one_line(err) and "no marker position" in err, err


def test_a_segment_too_long_to_be_one_is_refused(tmp_path, small_markers):
    model = tmp_path / "long.toml"
    model.write_text(MODEL.read_text().replace("length = 0.45", "length = 1e308", 1))
    assert "1e308" in model.read_text()
    code, err = run_cli(fit_argv(model, small_markers, tmp_path / "o"))
    assert code == 2 and one_line(err) and "no body segment" in err, err


def test_noise_free_markers_get_their_exact_pose_at_once_and_say_why_no_posterior(tmp_path, capsys):
    from bayesik.io import read_model
    from bayesik.kinematics import chain_markers

    model = read_model(MODEL).model
    markers = chain_markers(np.array([[0.0, 0.9, -1.4, -0.6]] * 3), model)
    header = ",".join(f"{n}_{a}" for n in model.marker_names for a in "xy")
    rows = [",".join(f"{v:.17g}" for v in frame.ravel()) for frame in markers]
    path = tmp_path / "exact.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    assert (
        main(["fit", "--model", str(MODEL), "--markers", str(path), "--out", str(tmp_path / "o")])
        == 0
    )
    out = capsys.readouterr().out
    assert "no posterior.nc" in out
    import pandas as pd

    table = pd.read_csv(tmp_path / "o" / "estimates.csv")
    assert table["status"].str.startswith("noise-free(sigma_hat").all(), table["status"]
    assert not (tmp_path / "o" / "posterior.nc").exists()


@pytest.mark.parametrize(
    "entry, message",
    [
        ("rx = { normal = [1e6, 1e-9] }", "a pose, not a distance"),
        ("rx = { normal = [0.0, 1e-12] }", "no data can resolve"),
        ("rx = { student_t = [0, 1e-12, 1e-3] }", "degrees of freedom of at least 1"),
        ("phi1 = { uniform = [0.0, 1e-12] }", "no data can resolve"),
    ],
)
def test_a_prior_that_cannot_be_sampled_is_refused_not_sampled_for_ever(
    tmp_path, small_markers, entry, message
):
    model = tmp_path / "degenerate.toml"
    model.write_text(MODEL.read_text().replace("[priors]\n", f"[priors]\n{entry}\n"))
    argv = [*fit_argv(model, small_markers, tmp_path / "o"), "--prior", "custom"]
    code, err = run_cli(argv)
    assert code == 2 and one_line(err) and message in err, err


# ----------------------------------------------------------------------------- signals


@pytest.mark.slow
def test_sigterm_to_fit_is_ctrl_c_and_leaves_no_staging_folder(tmp_path):
    out = tmp_path / "out"
    process = subprocess.Popen(
        [*CLI, *map(str, fit_argv(MODEL, MARKERS, out))],
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not any(tmp_path.glob(".bayesik-staging-*")):
        time.sleep(0.05)  # until the fit has made its staging folder
    assert any(tmp_path.glob(".bayesik-staging-*")), "fit never staged"
    time.sleep(1.5)  # into the sampling, where JAX's callbacks run (one swallowed Ctrl-C)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "interrupted" in err.splitlines()[-1]
    assert not any(tmp_path.glob(".bayesik-staging-*")) and not out.exists()


@pytest.mark.slow
def test_ctrl_c_two_seconds_into_a_study_ends_it_and_resume_finishes_it(tmp_path):
    # it was swallowed inside a JAX garbage-collection callback in 4 of 8 tries:
    # a fragment printed and the run finished with exit 0
    out = tmp_path / "study"
    argv = [*CLI, "study", "--model", "chain1", "--n", "2000", "--out", str(out), "--quiet"]
    process = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / "chunks").exists():
        time.sleep(0.05)
    time.sleep(2.0)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert err.splitlines()[-1].endswith("rerun with --resume to continue where it stopped"), err
    assert not (out / "table1.csv").exists()


# ----------------------------------------------------------------------------- fuzz


hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies

CELLS = st.one_of(
    st.sampled_from(["", "nan", "NA", "inf", "-inf", "1e308", "-1e300", "0", "x", '"', ",", "1,5"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=6),
)


def mutate_lines(lines: list[str], data) -> list[str]:
    lines = list(lines)
    for _ in range(data.draw(st.integers(1, 3))):
        if not lines:
            break
        i = data.draw(st.integers(0, len(lines) - 1))
        kind = data.draw(st.sampled_from(["drop", "twice", "cell", "cut", "junk"]))
        if kind == "drop":
            del lines[i]
        elif kind == "twice":
            lines.insert(i, lines[i])
        elif kind == "cut":
            lines[i] = lines[i][: data.draw(st.integers(0, max(len(lines[i]) - 1, 0)))]
        elif kind == "junk":
            lines.insert(i, data.draw(st.text(max_size=20)))
        else:
            parts = lines[i].replace("=", ",").split(",")
            j = data.draw(st.integers(0, len(parts) - 1))
            parts[j] = data.draw(CELLS)
            lines[i] = (
                ",".join(parts) if "=" not in lines[i] else lines[i].split("=")[0] + "= " + parts[j]
            )
    return lines


def check_contract(model, markers, out) -> None:
    code, err = run_cli(fit_argv(model, markers, out, "--ls-only", "--quiet"))
    assert code in (0, 2), err
    if code == 2:
        assert one_line(err), err
        assert not out.exists(), "a refused run wrote its folder"
    else:
        assert (out / "estimates.csv").is_file()
        assert err == "", err  # --quiet: not a warning on stderr either


FUZZ = hypothesis.settings(
    max_examples=20,
    deadline=None,
    derandomize=True,
    suppress_health_check=list(hypothesis.HealthCheck),
    database=None,
)


@pytest.mark.slow
@pytest.mark.filterwarnings("error::RuntimeWarning")  # NumPy's would reach a user's stderr
@FUZZ
@hypothesis.given(data=st.data())
def test_fuzzed_model_files_are_fitted_or_refused_in_one_line(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("fuzz-model")
    lines = mutate_lines(MODEL.read_text().splitlines(), data)
    model = folder / "model.toml"
    model.write_text("\n".join(lines) + "\n", errors="surrogatepass")
    markers = folder / "markers.csv"
    markers.write_text("\n".join(MARKERS.read_text().splitlines()[:6]) + "\n")
    check_contract(model, markers, folder / "out")


@pytest.mark.slow
@pytest.mark.filterwarnings("error::RuntimeWarning")  # NumPy's would reach a user's stderr
@FUZZ
@hypothesis.given(data=st.data(), crlf=st.booleans(), bom=st.booleans())
def test_fuzzed_marker_files_are_fitted_or_refused_in_one_line(tmp_path_factory, data, crlf, bom):
    folder = tmp_path_factory.mktemp("fuzz-markers")
    lines = mutate_lines(MARKERS.read_text().splitlines()[:6], data)
    text = ("\r\n" if crlf else "\n").join(lines) + "\n"
    markers = folder / "markers.csv"
    markers.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode("utf-8", "surrogatepass"))
    check_contract(MODEL, markers, folder / "out")


def _corrupted(tmp_path, how: str):
    """The 2-link example with one of the mistakes a fuzzing run found marked ``ok``."""
    import pandas as pd

    model, markers = tmp_path / "model.toml", tmp_path / "markers.csv"
    model.write_text(MODEL.read_text())
    table = pd.read_csv(MARKERS).iloc[:80]  # 80 frames: > 95% is 77 or more
    if how == "segment length 0.40 for 0.45":
        model.write_text(MODEL.read_text().replace("length = 0.45", "length = 0.40", 1))
    elif how == "x and y of a marker swapped":
        table = table.rename(columns={"thigh1_x": "thigh1_y", "thigh1_y": "thigh1_x"})
    elif how == "one marker in metres among millimetres":
        table[["shank1_x", "shank1_y"]] /= 1000.0
    elif how == "two labels swapped":
        swap = {f"thigh2_{a}": f"shank3_{a}" for a in "xy"}
        table = table.rename(columns={**swap, **{v: k for k, v in swap.items()}})
    table.to_csv(markers, index=False)
    return model, markers


@pytest.mark.parametrize(
    "how",
    [
        "segment length 0.40 for 0.45",
        "x and y of a marker swapped",
        "one marker in metres among millimetres",
        "two labels swapped",
    ],
)
def test_a_silent_mistake_in_the_files_is_flagged_in_every_frame(tmp_path, how):
    import pandas as pd

    model, markers = _corrupted(tmp_path, how)
    code, err = run_cli(fit_argv(model, markers, tmp_path / "o", "--ls-only", "--quiet"))
    if how == "two labels swapped":  # refused outright by the spacing check
        assert code == 2 and one_line(err) and "as far apart" in err, err
        return
    assert code == 0, err
    status = pd.read_csv(tmp_path / "o" / "estimates.csv")["status"]
    assert status.str.contains("misfit").mean() > 0.95, status.value_counts().head()


@pytest.mark.parametrize("command", ["fit", "study", "reproduce"])
def test_a_second_run_into_an_output_folder_in_use_is_refused(tmp_path, small_markers, command):
    from bayesik.io.output import folder_lock, lock_path

    out = tmp_path / "busy"
    argv = {
        "fit": fit_argv(MODEL, small_markers, out, "--ls-only"),
        "study": ["study", "--model", "chain1", "--n", "2", "--out", out],
        "reproduce": ["reproduce", "--n", "2", "--out", out],
    }[command]
    with folder_lock(out, command):
        code, err = run_cli(argv)
    assert code == 2 and one_line(err) and "in use by another bayesik run" in err, err
    assert not out.exists() and not lock_path(out).exists()


def test_study_resume_on_an_unreadable_record_is_one_line(tmp_path):
    out = tmp_path / "study"
    argv = ["study", "--model", "chain1", "--config", "truth-blind", "--n", "2", "--out", out]
    assert run_cli([*argv, "--quiet"])[0] == 0
    (manifest,) = out.rglob("manifest.json")
    manifest.write_text('{"model": "chain1", "n":')  # cut short
    code, err = run_cli([*argv, "--quiet", "--resume"])
    assert code == 2 and one_line(err) and "unreadable" in err, err


WORKER_PARENT = """
import multiprocessing, os, sys, time
from concurrent import futures
from bayesik.study.reproduce import die_with_parent

def pid_then_sleep():
    time.sleep(0.2)
    return os.getpid()

def sleep():
    time.sleep(600)

if __name__ == "__main__":
    context = multiprocessing.get_context("spawn")
    pool = futures.ProcessPoolExecutor(
        1, mp_context=context, initializer=die_with_parent, initargs=(os.getpid(),)
    )
    print(pool.submit(pid_then_sleep).result(), flush=True)
    pool.submit(sleep)
    time.sleep(600)
"""


@pytest.mark.slow
def test_reproduces_workers_end_when_the_run_is_killed(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(WORKER_PARENT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    worker = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)  # the parent alone, as a scheduler's kill might
    parent.wait(timeout=60)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        with contextlib.suppress(ChildProcessError):
            os.waitpid(worker, os.WNOHANG)  # not our child; reaped by init
        time.sleep(0.1)
    else:
        os.kill(worker, signal.SIGKILL)
        pytest.fail("the worker outlived its parent by 30 s")


def test_an_ls_only_fit_over_an_old_result_leaves_no_stale_posterior(tmp_path, small_markers):
    out = tmp_path / "o"
    assert run_cli(fit_argv(MODEL, small_markers, out, "--quiet", "--bayes-every", "5"))[0] == 0
    assert (out / "posterior.nc").exists()
    code, err = run_cli(fit_argv(MODEL, small_markers, out, "--quiet", "--ls-only", "--overwrite"))
    assert code == 0, err
    assert not (out / "posterior.nc").exists()  # the folder is replaced as a set


def test_a_csv_with_cr_only_line_endings_reads_as_with_lf(tmp_path, small_markers):
    from bayesik.io import read_markers, read_model

    model = read_model(MODEL).model
    cr = tmp_path / "cr.csv"
    cr.write_bytes(small_markers.read_bytes().replace(b"\n", b"\r"))
    a = read_markers(small_markers, model, "mm").markers_m
    b = read_markers(cr, model, "mm").markers_m
    np.testing.assert_array_equal(a, b)


WALK = pathlib.Path(__file__).parent / "data" / "opensim-core" / "subject01_walk1.trc"
THIGH = EXAMPLES / "lab" / "thigh_cluster.toml"


def mutated_walk(data) -> list[str]:
    """The real walk's header and first frames (tab-separated), mutated."""
    lines = [line.replace("\t", ",") for line in WALK.read_text().splitlines()[:12]]
    return [line.replace(",", "\t") for line in mutate_lines(lines, data)]  # it splits on commas


@pytest.mark.slow
@pytest.mark.filterwarnings("error::RuntimeWarning")  # NumPy's would reach a user's stderr
@FUZZ
@hypothesis.given(data=st.data())
def test_fuzzed_trc_files_are_fitted_or_refused_in_one_line(tmp_path_factory, data):
    # the real walk's header and first frames, mutated, read into the thigh cluster
    folder = tmp_path_factory.mktemp("fuzz-trc")
    lines = mutated_walk(data)
    markers = folder / "walk.trc"
    markers.write_text("\n".join(lines) + "\n", errors="surrogatepass")
    check_contract(THIGH, markers, folder / "out")  # --units mm: the file's own


# ----------------------------------------------------------------------------- replacing a set


def _old_result(out: pathlib.Path) -> dict[str, bytes]:
    out.mkdir()
    (out / "estimates.csv").write_text("old\n")
    (out / "report.md").write_text("old report\n")
    return {path.name: path.read_bytes() for path in out.iterdir()}


def _held(out: pathlib.Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in out.iterdir()}


def test_a_result_folder_is_exchanged_whole_in_one_step(tmp_path, monkeypatch):
    from bayesik.io import output

    out = tmp_path / "o"
    _old_result(out)
    steps = []
    real_replace = os.replace
    monkeypatch.setattr(output.os, "replace", lambda *a: steps.append(a) or real_replace(*a))
    with output.staged_output(out, overwrite=True) as staging:
        (staging / "estimates.csv").write_text("new\n")
    assert _held(out) == {"estimates.csv": b"new\n"}
    assert steps == []  # one renameat2(RENAME_EXCHANGE), no pair of renames
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_a_kill_between_the_fallbacks_two_renames_is_undone_by_the_next_run(
    tmp_path, monkeypatch, small_markers
):
    from bayesik.io import output

    out = tmp_path / "o"
    old = _old_result(out)
    monkeypatch.setattr(output, "_exchange", lambda first, second: False)  # as on some mounts
    real_replace = os.replace

    def killed_after_the_first(source, target):
        if pathlib.Path(target).parent != tmp_path:  # the old set, moved aside
            return real_replace(source, target)
        raise KeyboardInterrupt  # the kill, before the new set is moved in

    monkeypatch.setattr(output.os, "replace", killed_after_the_first)
    with pytest.raises(KeyboardInterrupt), output.staged_output(out, overwrite=True) as staging:
        (staging / "estimates.csv").write_text("new\n")
    monkeypatch.setattr(output.os, "replace", real_replace)
    assert not out.exists()  # what a SIGKILL there leaves: the old set is aside
    assert any(p.name.startswith(".bayesik-staging-o.old.") for p in tmp_path.iterdir())
    # the next run into it puts the old set back as it takes the lock, then refuses it
    code, err = run_cli(fit_argv(MODEL, small_markers, out, "--ls-only"))
    assert code == 2 and "not empty" in err, err
    assert _held(out) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o", "small.csv"]


def test_a_study_that_fails_over_an_overwritten_folder_puts_the_old_contents_back(
    tmp_path, monkeypatch
):
    import bayesik.study.runner as runner

    out = tmp_path / "o"
    old = _old_result(out)

    def broken(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out))

    monkeypatch.setattr(runner, "run_chunk", broken)
    argv = ["study", "--model", "chain1", "--n", "2", "--out", out, "--overwrite", "--quiet"]
    code, err = run_cli(argv)
    assert code == 2 and one_line(err) and "No space left" in err, err
    assert _held(out) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]
    monkeypatch.undo()
    assert run_cli(argv)[0] == 0  # and once it succeeds, the old contents are gone
    held = [path.name for path in out.iterdir()]
    assert "report.md" not in held and "table1.csv" in held


@pytest.fixture()
def small_disk(tmp_path):
    """A real 256 kB file system (tmpfs), mounted for the test: needs root."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def _fill(disk: pathlib.Path, leave: int) -> None:
    """Fill ``disk`` until about ``leave`` bytes are free."""
    free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
    (disk / "filler").write_bytes(b"\0" * max(free - leave, 0))


def test_a_full_disk_is_one_line_exit_2_and_leaves_the_old_result_intact(small_disk, small_markers):
    out = small_disk / "o"
    old = _old_result(out)
    _fill(small_disk, leave=24_000)  # the lock and a few small files fit, the figure not
    code, err = run_cli(fit_argv(MODEL, small_markers, out, "--ls-only", "--overwrite", "--quiet"))
    assert code == 2 and one_line(err) and "No space left on device" in err, err
    assert _held(out) == old
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler", "o"]  # no staging, no lock


def test_a_name_too_long_for_the_file_system_is_one_line_exit_2(tmp_path, small_markers):
    out = tmp_path / ("r" * 300)
    code, err = run_cli(fit_argv(MODEL, small_markers, out, "--ls-only", "--quiet"))
    assert code == 2 and one_line(err) and "File name too long" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.csv"]


# ----------------------------------------------------------------------------- wide fuzz, cheap

READ_FUZZ = hypothesis.settings(FUZZ, max_examples=150)
"""The readers alone, in this process: many cases for little time."""


def read_or_refuse(read) -> None:
    """``read()`` returns, or raises BadInput with a one-line message; nothing else."""
    from bayesik.io import BadInput

    try:
        read()
    except BadInput as problem:
        assert str(problem) and "\n" not in str(problem), repr(str(problem))


@pytest.mark.filterwarnings("error::RuntimeWarning")
@READ_FUZZ
@hypothesis.given(data=st.data())
def test_many_fuzzed_model_files_are_read_or_refused_in_one_line(tmp_path_factory, data):
    from bayesik.io import read_model

    source = data.draw(st.sampled_from([MODEL, THIGH, EXAMPLES / "rotation.toml"]))
    model = tmp_path_factory.mktemp("read-model") / "model.toml"
    model.write_text("\n".join(mutate_lines(source.read_text().splitlines(), data)) + "\n")
    read_or_refuse(lambda: read_model(model))


@pytest.mark.filterwarnings("error::RuntimeWarning")
@READ_FUZZ
@hypothesis.given(data=st.data(), trc=st.booleans())
def test_many_fuzzed_marker_files_are_read_or_refused_in_one_line(tmp_path_factory, data, trc):
    from bayesik.io import load_recording

    folder = tmp_path_factory.mktemp("read-markers")
    if trc:
        lines = mutated_walk(data)
        model, markers, units = THIGH, folder / "walk.trc", None
    else:
        lines = mutate_lines(MARKERS.read_text().splitlines()[:8], data)
        model, markers, units = MODEL, folder / "markers.csv", "mm"
    markers.write_text("\n".join(lines) + "\n", errors="surrogatepass")
    read_or_refuse(lambda: load_recording(model, markers, units, None))


HOSTILE_VALUES = st.one_of(
    st.sampled_from(
        ["", "-1", "0", "1", "2", "1e9", "nan", "inf", "-inf", "0x10", "1_000", " 3", "३"]
    ),
    st.integers(-(2**80), 2**80).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=8),
)


def _subcommands() -> dict:
    import argparse

    from bayesik.cli import build_parser

    parser = build_parser()
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


@pytest.mark.parametrize("name", sorted(_subcommands()))
@hypothesis.settings(FUZZ, max_examples=25)
@hypothesis.given(data=st.data())
def test_fuzzed_arguments_are_one_line_exit_2_or_parse(tmp_path_factory, data, name):
    # every option of every subcommand with hostile values; parsing ends in one
    # line and exit 2, or parses; a parsed fit runs (LS only) to exit 0 or 2
    from bayesik.cli import build_parser

    parser = build_parser()
    options = [
        action
        for action in _subcommands()[name]._actions
        if action.option_strings and action.nargs != 0 and action.dest != "help"
    ]
    folder = tmp_path_factory.mktemp("fuzz-args")
    argv = [name]
    if name == "fit":
        argv += ["--model", MODEL, "--markers", MARKERS.parent / "chain2_markers.csv"]
        argv += ["--units", "mm", "--out", folder / "out", "--ls-only", "--quiet"]
    for action in data.draw(st.lists(st.sampled_from(options), min_size=1, max_size=3)):
        choices = list(action.choices or [])
        value = data.draw(st.one_of(HOSTILE_VALUES, st.sampled_from(choices or ["1"])))
        argv += [action.option_strings[-1], value]
    argv = [str(arg) for arg in argv]
    err = stdio.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(stdio.StringIO()):
            parsed = parser.parse_args(argv)
    except Exception as problem:  # the CLI's one error path must take it
        code, message = run_cli(argv)
        assert code == 2 and one_line(message), (argv, problem, message)
        return
    if name == "fit" and parsed.out == str(folder / "out") and parsed.markers.endswith(".csv"):
        code, message = run_cli(argv)
        assert code in (0, 2) and (one_line(message) if code else message == ""), (argv, message)


@pytest.mark.parametrize("name", sorted(_subcommands()))
def test_every_numeric_option_states_its_limits_in_help(name):
    parser = _subcommands()[name]
    text = " ".join(parser.format_help().split())
    for action in parser._actions:
        assert action.type not in (int, float), f"{action.option_strings}: unbounded"
        limits = getattr(action.type, "limits", None)
        if limits:
            assert limits in text, (action.option_strings, limits)


@pytest.mark.parametrize(
    "entry", ["phi1 = { normal = [2.5, 0.001] }", "phi1 = { student_t = [2.5, 1e-4, 1] }"]
)
def test_a_custom_prior_that_contradicts_the_data_is_flagged_not_sampled_for_minutes(
    tmp_path, entry
):
    # these took 43-108 s for 3 frames (chains disagreeing at the end); flagged, ~0 s
    import pandas as pd

    markers = tmp_path / "tiny.csv"
    markers.write_text("\n".join(MARKERS.read_text().splitlines()[:4]) + "\n")
    model = tmp_path / "conflict.toml"
    model.write_text(MODEL.read_text().replace("[priors]\n", f"[priors]\n{entry}\n"))
    argv = [*fit_argv(model, markers, tmp_path / "o", "--quiet"), "--prior", "custom"]
    code, err = run_cli(argv)
    assert code == 0, err
    table = pd.read_csv(tmp_path / "o" / "estimates.csv")
    assert table["status"].str.startswith("prior-conflict(phi1 LS ").all(), table["status"]
    assert table["phi1_mean"].isna().all() and table["phi1_ls"].notna().all()


def test_prior_conflict_measures_the_distance_in_sd_on_the_nearest_branch():
    from bayesik.bayes.priors import Custom, Normal, StudentT, Uniform

    prior = Custom(
        {
            "rx": Normal(0.1, 0.003),
            "phi1": Uniform(-0.5, 0.5),
            "phi2": Normal(np.pi - 0.01, 0.03),
            "phi3": StudentT(0.0, 0.004, 3.0),
        }
    )
    names = ("rx", "ry", "phi1", "phi2", "phi3")
    q = np.array([[0.1 + 0.02, 5.0, 0.6, -np.pi + 0.03, 0.0], [0.1, 0.0, 0.2, np.pi, 0.05]])
    sd = np.full((2, 5), 0.004)
    z = prior.conflict(names, q, sd, np.array([False, False, True, True, True]))
    expected = [
        [0.02 / 0.005, 0.0, 0.1 / 0.004, 0.04 / np.hypot(0.03, 0.004), 0.0],
        [0.0, 0.0, 0.0, 0.01 / np.hypot(0.03, 0.004), 0.05 / np.hypot(0.004, 0.004)],
    ]
    np.testing.assert_allclose(z, expected, rtol=1e-9, atol=1e-12)
