"""The study runner: contract columns, chunking and resumption invariance, truth-blindness.

These run the real estimators (LS and the B-IK engine) on a handful of
simulations. Every test uses N_SIMS simulations and chunks of N_SIMS or
N_SIMS // 2, so that the sampler compiles for few batch shapes.
"""

import json
import os

import numpy as np
import pandas as pd
import pytest

from bayesik.bayes import Posterior
from bayesik.io.output import write_text_atomic
from bayesik.io.tables import concatenate_csv, read_csv, write_csv_atomic
from bayesik.ls import LSResult
from bayesik.models import model_by_name
from bayesik.simulate import simulate
from bayesik.study import runner
from bayesik.study.configs import CONFIG_NAMES, config_by_name
from bayesik.study.runner import ResumeMismatchError, estimate_all, model_stream, run_study
from bayesik.study.tables import TABLE1_COLUMNS, TABLE2_COLUMNS
from bayesik.study.tidy import ESTIMATE_COLUMNS
from bayesik.truth import Truth

N_SIMS = 6
CONTRACT_HEADER = (
    "config,model,sim,sigma,param,truth,method,estimate,ci_low,ci_high,duration_s,rhat,ess_bulk"
)
TIMING = ["duration_s"]


def header(path) -> str:
    with open(path, encoding="utf-8") as stream:
        return stream.readline().rstrip("\n")


def without_timing(frame: pd.DataFrame) -> pd.DataFrame:
    timing = ("duration_s", "compile_s", "wall_s")
    return frame.drop(columns=[c for c in timing if c in frame.columns])


@pytest.fixture(scope="module")
def chain1_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("chain1")
    written = run_study("chain1", "truth-blind", N_SIMS, 3, out, progress=False)
    return out, written


@pytest.mark.slow
def test_estimates_keep_the_contract_columns_and_units(chain1_study):
    out, written = chain1_study
    assert header(out / "estimates.csv") == CONTRACT_HEADER
    assert ",".join(ESTIMATE_COLUMNS) == CONTRACT_HEADER
    # the contract's columns (DESIGN.md) come first
    assert TABLE1_COLUMNS == ("config", "model", "reference", "param", "pct_bayes_better", "n")
    assert TABLE2_COLUMNS == ("config", "model", "method", "mean_duration_s", "n")
    assert header(out / "table1.csv").startswith(",".join(TABLE1_COLUMNS) + ",")
    assert header(out / "table2.csv").startswith(",".join(TABLE2_COLUMNS) + ",")
    for name in ("table1.md", "table2.md", "config.json", "poses.csv"):
        assert (out / name).exists()
    estimates = read_csv(out / "estimates.csv")
    methods = ["ls", "ls-bfgs", "bayes"]
    assert len(estimates) == N_SIMS * len(methods) * 3
    assert list(estimates["method"].unique()) == methods
    assert list(estimates["param"].unique()) == ["rx", "ry", "phi1"]
    assert (estimates["config"] == "truth-blind").all() and (estimates["model"] == "chain1").all()
    # SI units: sigma in metres from the design's 0.2-2 mm, angles in radians
    assert estimates["sigma"].between(0.2e-3, 2e-3).all()
    phi = estimates[estimates["param"] == "phi1"]
    assert (np.abs(phi["truth"]) < np.pi / 2).all()
    bayes = estimates[estimates["method"] == "bayes"]
    assert bayes[["ci_low", "ci_high", "rhat", "ess_bulk"]].notna().all().all()
    # radians, not degrees: with sigma 0.2-2 mm on the 0.45 m segment (plate at
    # 0.3 m) phi1's sd is ~sigma / (0.3 m x sqrt(4 markers)), 3e-4 to 3e-3 rad,
    # so a 95% interval is 1e-3 to 2e-2 rad wide (in degrees it would be 57x that)
    width = (bayes["ci_high"] - bayes["ci_low"])[bayes["param"] == "phi1"]
    assert width.between(1e-4, 0.1).all(), width.describe()
    ls_rows = estimates[estimates["method"] == "ls"]
    assert ls_rows[["ci_low", "ci_high"]].notna().all().all()
    assert ls_rows[["rhat", "ess_bulk"]].isna().all().all()
    bfgs = estimates[estimates["method"] == "ls-bfgs"]
    assert bfgs[["ci_low", "ci_high", "rhat", "ess_bulk"]].isna().all().all()
    assert (estimates["duration_s"] > 0).all()


@pytest.mark.slow
def test_config_json_states_the_configuration_and_what_it_takes_from_the_truth(chain1_study):
    out, _ = chain1_study
    record = json.loads((out / "config.json").read_text())
    assert record["study_config"] == json.loads(json.dumps(config_by_name("truth-blind").to_dict()))
    assert record["seed"] == 3 and record["n"] == N_SIMS and record["design"] == "code-2021"
    assert record["oracles_built"] == [] and record["study_config"]["truth_uses"] == []
    assert "package_version" in record and "subset" in record


@pytest.mark.slow
def test_table1_counts_every_simulation(chain1_study):
    out, _ = chain1_study
    table1 = read_csv(out / "table1.csv")
    assert set(table1["reference"]) == {"ls", "ls-bfgs"}
    assert (table1["n"] == N_SIMS).all()
    # the percentages are those of the estimates file itself
    estimates = read_csv(out / "estimates.csv")
    rows = estimates[estimates["param"] == "phi1"].set_index(["sim", "method"])
    error = (rows["estimate"] - rows["truth"]).abs()
    better = error.xs("bayes", level="method") < error.xs("ls", level="method")
    cell = table1[(table1["reference"] == "ls") & (table1["param"] == "phi1")]
    assert cell["pct_bayes_better"].iloc[0] == pytest.approx(100 * better.mean())
    poses = read_csv(out / "poses.csv")
    flagged = int((~poses.loc[poses["method"] == "bayes", "converged"]).sum())
    assert (table1["n_flagged"] == flagged).all()


@pytest.mark.slow
def test_chunking_does_not_change_the_estimates(chain1_study, tmp_path):
    out, _ = chain1_study
    run_study("chain1", "truth-blind", N_SIMS, 3, tmp_path, progress=False, chunk_size=N_SIMS // 2)
    assert len(list((tmp_path / "chunks").glob("*.estimates.csv"))) == 2
    for name in ("estimates.csv", "poses.csv"):
        whole, chunked = read_csv(out / name), read_csv(tmp_path / name)
        pd.testing.assert_frame_equal(without_timing(whole), without_timing(chunked))
    assert (out / "table1.csv").read_bytes() == (tmp_path / "table1.csv").read_bytes()


@pytest.mark.slow
def test_resume_after_a_kill_gives_the_uninterrupted_results(tmp_path, monkeypatch):
    args = ("chain1", "truth-blind", N_SIMS, 3)
    half = N_SIMS // 2
    uninterrupted = tmp_path / "uninterrupted"
    run_study(*args, uninterrupted, progress=False, chunk_size=half)

    killed = tmp_path / "killed"
    real_run_chunk = runner.run_chunk
    calls = []

    def dies_on_the_second_chunk(*chunk_args):
        calls.append(chunk_args)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_run_chunk(*chunk_args)

    monkeypatch.setattr(runner, "run_chunk", dies_on_the_second_chunk)
    with pytest.raises(KeyboardInterrupt):
        run_study(*args, killed, progress=False, chunk_size=half)
    assert not (killed / "estimates.csv").exists()
    assert len(list((killed / "chunks").glob("*.estimates.csv"))) == 1
    # a half-written temporary file, as a kill during a write would leave
    (killed / "chunks" / ".sims-000003-000005.estimates.csv.abc.tmp").write_text("config,mo")

    resumed_chunks = []
    monkeypatch.setattr(
        runner, "run_chunk", lambda *a: resumed_chunks.append(a[2]) or real_run_chunk(*a)
    )
    run_study(*args, killed, resume=True, progress=False, chunk_size=half)
    assert [list(sims) for sims in resumed_chunks] == [list(range(half, N_SIMS))]
    assert not list((killed / "chunks").glob(".*.tmp"))
    for name in ("estimates.csv", "poses.csv"):
        pd.testing.assert_frame_equal(
            without_timing(read_csv(uninterrupted / name)), without_timing(read_csv(killed / name))
        )
    assert (uninterrupted / "table1.csv").read_bytes() == (killed / "table1.csv").read_bytes()


@pytest.mark.slow
def test_resume_refuses_a_folder_of_another_study(chain1_study):
    out, _ = chain1_study
    with pytest.raises(ResumeMismatchError, match="seed"):
        run_study("chain1", "truth-blind", N_SIMS, 4, out, resume=True, progress=False)


def swapped_truth(truth: Truth) -> Truth:
    return Truth(
        q=truth.q[::-1] + 0.05,
        sigma_m=truth.sigma_m[::-1] * 1.7,
        param_names=truth.param_names,
        sim=truth.sim,
    )


def estimates_of(results: dict) -> dict[str, np.ndarray]:
    """Every number an estimator produced (not its timing)."""
    numbers = {}
    for method, result in results.items():
        if isinstance(result, LSResult):
            numbers[f"{method}.q"] = result.q
            numbers[f"{method}.sigma_hat"] = result.sigma_hat_m
        else:
            assert isinstance(result, Posterior)
            numbers[f"{method}.draws"] = result.draws
            numbers[f"{method}.sigma_draws"] = result.sigma_draws
    return numbers


@pytest.mark.slow
@pytest.mark.parametrize("model_name", ["chain1", "rotation"])
def test_truth_blind_study_estimates_are_bit_identical_under_another_truth(model_name):
    config = config_by_name("truth-blind")
    stream = model_stream(model_name)
    truth, obs = simulate(model_by_name(model_name), config.design, N_SIMS, seed=5, stream=stream)
    first = estimates_of(estimate_all(obs, truth, config, 5, stream)[0])
    second = estimates_of(estimate_all(obs, swapped_truth(truth), config, 5, stream)[0])
    assert first.keys() == second.keys() and "bayes.draws" in first
    for name in first:
        np.testing.assert_array_equal(first[name], second[name], err_msg=name)


@pytest.mark.slow
@pytest.mark.parametrize("config_name", ["published-2019", "corrigendum-2021"])
def test_the_invariant_can_fail_configurations_that_use_the_truth(config_name):
    config = config_by_name(config_name)
    stream = model_stream("chain1")
    truth, obs = simulate(model_by_name("chain1"), config.design, N_SIMS, seed=5, stream=stream)
    first = estimates_of(estimate_all(obs, truth, config, 5, stream)[0])
    second = estimates_of(estimate_all(obs, swapped_truth(truth), config, 5, stream)[0])
    assert not np.array_equal(first["bayes.draws"], second["bayes.draws"])


def test_each_configuration_states_exactly_what_it_takes_from_the_truth():
    from bayesik.oracle import OracleNoise, OraclePose, OracleStart

    oracles = {name: config_by_name(name).oracles() for name in CONFIG_NAMES}
    assert oracles["truth-blind"] == {}
    assert oracles["corrigendum-2021"] == {"init": OracleStart, "oracle_noise": OracleNoise}
    assert oracles["published-2019"] == {
        "init": OracleStart,
        "oracle_noise": OracleNoise,
        "oracle_pose": OraclePose,
    }
    # every oracle built is stated in words, and nothing more
    for name in CONFIG_NAMES:
        uses = config_by_name(name).truth_uses
        said = {
            "init": any("started at the true pose" in u for u in uses),
            "oracle_noise": any("true precision" in u for u in uses),
            "oracle_pose": any("centred on the true pose" in u for u in uses),
        }
        assert {k for k, v in said.items() if v} == set(oracles[name]), name
    assert config_by_name("truth-blind").truth_uses == ()
    with pytest.raises(ValueError, match="unknown configuration"):
        config_by_name("published-2020")


def test_a_write_that_dies_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "table1.csv"
    path.write_text("old")

    def killed(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        write_text_atomic(path, "new")
    assert path.read_text() == "old"
    assert sorted(tmp_path.iterdir()) == [path]


def test_joined_csv_files_keep_their_rows_byte_for_byte(tmp_path):
    parts = []
    for k, values in enumerate(([0.1, 1 / 3], [2e-17])):
        parts.append(tmp_path / f"part{k}.csv")
        write_csv_atomic(pd.DataFrame({"x": values, "y": "a"}), parts[-1])
    joined = concatenate_csv(parts, tmp_path / "all.csv")
    assert joined.read_text() == "x,y\n0.1,a\n0.3333333333333333,a\n2e-17,a\n"
    np.testing.assert_array_equal(read_csv(joined)["x"], [0.1, 1 / 3, 2e-17])
    write_csv_atomic(pd.DataFrame({"z": [1]}), tmp_path / "other.csv")
    with pytest.raises(ValueError, match="different header"):
        concatenate_csv([parts[0], tmp_path / "other.csv"], tmp_path / "bad.csv")


def test_the_authors_rotation_scores_the_translation_as_the_cor():
    # corrigendum-2021 and published-2019 follow the authors' code: Soderkvist,
    # ls, ls-bfgs and B-IK report the translation d of x -> R x + d, Halvorsen the
    # CoR; truth-blind reports the CoR for every method
    from bayesik.ls.rotation import soderkvist_transform

    truth, obs = simulate(model_by_name("rotation"), "code-2021-table1", 6, seed=4)
    _, translation = soderkvist_transform(obs)
    authors, _ = estimate_all(obs, truth, config_by_name("corrigendum-2021"), seed=0, stream=3)
    ours, _ = estimate_all(obs, truth, config_by_name("truth-blind"), seed=0, stream=3)
    np.testing.assert_allclose(authors["soderkvist"].q[:, :2], translation, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(authors["halvorsen"].q, ours["halvorsen"].q)
    assert authors["bayes"].param_names == ("dx", "dy", "dphi")
    assert ours["bayes"].param_names == ("rx", "ry", "dphi")
    # B-IK's prior d ~ N(d_Soderkvist, 1 mm) and its likelihood both centre on
    # d_Soderkvist: the posterior mean is within a few of its sds of it
    gap = np.abs(authors["bayes"].mean - authors["soderkvist"].q)
    assert np.all(gap < 3 * authors["bayes"].sd)
    # and in the truth-blind study the CoR is the CoR
    np.testing.assert_allclose(ours["soderkvist"].q, ours["ls"].q, rtol=0, atol=1e-9)
    assert np.all(np.abs(ours["bayes"].mean - ours["ls"].q) < 4 * ours["bayes"].sd)
