"""The experiment engine: specs checked as they are read, one record per run written whole, resume, the local and
the Dask backends (a real scheduler and worker processes, one SIGKILLed mid-run), and the report's paired numbers."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from sb3_ertsq.experiment.engine import load_spec, pack, parse_spec, read_records, run_experiment
from sb3_ertsq.experiment.engine.analysis import collect, compare, report_experiment
from sb3_ertsq.experiment.engine.execute import execute_run
from sb3_ertsq.experiment.engine.spec import hash_definition
from sb3_ertsq.experiment.registry import ExperimentError
from sb3_ertsq.experiment.stats import paired_difference

ROOT = Path(__file__).resolve().parents[1]

TINY = """
name: tiny
seeds: {first: 0, count: 3}
tuning_seeds: [7]
envs:
  MountainCarEnv-v0: {episodes: 4, threshold: 1900}
  CartPole-v1: {steps: 600, evaluation_episodes: 2, settings: {bounds: [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]]}}
methods:
  qlearning: {algo: qlearning, hyperparams: defaults, label: Q-learning}
  dynaq: {algo: dynaq, hyperparams: defaults, overrides: {planning_steps: 3}}
  dynaq-more:
    {algo: dynaq, hyperparams: defaults, overrides: {planning_steps: 3}, env_overrides: {CartPole-v1: {planning_steps: 9}}}
reference: qlearning
final_episodes: 2
"""


def write_spec(folder: Path, text: str = TINY) -> Path:
    path = folder / "spec-in.yml"
    path.write_text(text)
    return path


def quiet(line: str) -> None:
    pass


# ------------------------------------------------------------------------------------------------- the spec
def test_the_shipped_specs_parse_and_use_the_cli_names() -> None:
    from sb3_ertsq.experiment import ALGORITHMS

    for path in sorted((ROOT / "experiments").glob("*.yml")):
        spec = load_spec(path)
        assert spec.runs(), path
        for key, method in spec.methods.items():
            assert key.split("-")[0] in (*ALGORITHMS, "dqn"), key
            assert key == method.algo or key.startswith(f"{method.algo}-"), key
    paper = load_spec(ROOT / "experiments" / "paper.yml")
    assert len(paper.seeds) >= 40
    classic = load_spec(ROOT / "experiments" / "classic-control.yml")
    assert len(classic.seeds) >= 20 and not set(classic.seeds) & set(classic.tuning_seeds)


@pytest.mark.parametrize("name", ["classic-control", "classic-control-variants", "classic-control-tiles"])
def test_every_method_of_the_classic_control_specs_builds_on_its_envs(name: str) -> None:
    """A renamed parameter or a bad YAML entry fails here, not an hour into a run."""
    from sb3_ertsq.experiment.engine.execute import make_model

    for run in load_spec(ROOT / "experiments" / f"{name}.yml").narrowed(n_seeds=1).runs():
        model = make_model(run)
        model.env.close()


@pytest.mark.parametrize("folder", sorted(p.name for p in (ROOT / "experiments" / "results").iterdir() if p.is_dir()))
def test_the_committed_records_are_still_the_runs_their_specs_give(folder: str) -> None:
    """A constructor argument added since (at its neutral value: NEUTRAL_ADDITIONS) leaves every committed record
    the run it was; a changed default would refuse them here, not in a user's report."""
    from sb3_ertsq.experiment.engine.records import finished_runs

    out = ROOT / "experiments" / "results" / folder
    spec = load_spec(out / "spec.yml") if (out / "spec.yml").exists() else load_spec(ROOT / "experiments" / f"{folder}.yml")
    records = read_records(out)
    assert records and finished_runs(spec, records, out)


def test_settings_layer_the_source_the_env_the_method_and_its_env_overrides() -> None:
    spec = parse_spec(TINY)
    cartpole, car = spec.envs["CartPole-v1"], spec.envs["MountainCarEnv-v0"]
    more = spec.methods["dynaq-more"]
    assert more.settings(cartpole) == {"bounds": [[-2.4, -3.0, -0.21, -3.5], [2.4, 3.0, 0.21, 3.5]], "planning_steps": 9}
    assert more.settings(car) == {"planning_steps": 3}
    paper = load_spec(ROOT / "experiments" / "paper.yml")
    ertsq = paper.methods["ertsq-mor"].settings(paper.envs["MazeEnv-v0"])
    assert ertsq["split_rule"] == "mor" and ertsq["bins"] == [60, 60] and "n_timesteps" not in ertsq


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("name: tiny", "nme: tiny"), "unknown key 'nme'"),
        (("{episodes: 4, threshold: 1900}", "{episodes: 4, steps: 9}"), "exactly one of"),
        (("{episodes: 4,", "{episodes: 4, max_episode_steps: 400,"), "but the env's time limit is 2000"),
        (("{first: 0, count: 3}", "[1, 1]"), "a seed appears twice"),
        (("{first: 0, count: 3}", "-1"), "seeds must be a list"),
        (("algo: qlearning,", "algo: qlearnin,"), "methods.qlearning.algo must be one of"),
        (("reference: qlearning", "reference: ertsq"), "reference 'ertsq' is not one of the methods"),
        (("env_overrides: {CartPole-v1:", "env_overrides: {Acrobot-v1:"), "not among the spec's envs"),
        (("hyperparams: defaults, label", "hyperparams: tuned, label"), "must be one of yaml, yaml/tile_coding, defaults"),
        (("threshold: 1900", "threshold: -3"), "threshold must be a number > 0"),
        (("CartPole-v1: {steps: 600,", "CartPole-v1: {steps: 600, threshold: 9,"), "needs an episode budget"),
        (("MountainCarEnv-v0: {", "NoSuchEnv-v0: {"), "NoSuchEnv"),
    ],
)
def test_a_bad_spec_is_refused_naming_what_is_wrong(change: tuple[str, str], message: str) -> None:
    old, new = change
    assert old in TINY
    with pytest.raises(ExperimentError, match=message):
        parse_spec(TINY.replace(old, new, 1))


def test_a_method_without_a_yaml_entry_for_an_env_is_refused_when_the_spec_is_read() -> None:
    text = TINY.replace("hyperparams: defaults, label: Q-learning", "label: Q-learning")
    assert parse_spec(text).methods["qlearning"].settings(parse_spec(text).envs["CartPole-v1"])["bins"] == 14
    # the package's qlearning.yml has CartPole-v1 (tuned) but no entry for Pendulum
    with pytest.raises(ExperimentError, match="no entry for Pendulum-v1"):
        parse_spec(
            text.replace("CartPole-v1: {steps: 600,", "Pendulum-v1: {steps: 600,").replace(
                "CartPole-v1: {planning", "Pendulum-v1: {planning"
            )
        )


def test_a_variant_source_reads_the_variant_folder_of_the_hyperparameter_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "tile_coding").mkdir()
    tiles = {"representation": "tile_coding", "representation_kwargs": {"tilings": 4}}
    entry = {
        "CartPole-v1": {"policy": "TabularPolicy", "gamma": 0.97, "policy_kwargs": tiles, "n_timesteps": 9},
        "MountainCarEnv-v0": {"gamma": 0.9},
    }
    (tmp_path / "tile_coding" / "qlearning.yml").write_text(yaml.safe_dump(entry))
    monkeypatch.setenv("SB3_ERTSQ_HYPERPARAMS", str(tmp_path))
    text = TINY.replace("hyperparams: defaults, label: Q-learning", "hyperparams: yaml/tile_coding, label: Q-learning")
    spec = parse_spec(text)
    settings = spec.methods["qlearning"].settings(spec.envs["CartPole-v1"])
    assert settings["gamma"] == 0.97 and settings["policy_kwargs"] == tiles and "n_timesteps" not in settings
    assert spec.methods["qlearning"].settings(spec.envs["MountainCarEnv-v0"])["gamma"] == 0.9


def test_narrowing_keeps_the_first_seeds_and_the_named_methods_and_envs() -> None:
    spec = parse_spec(TINY).narrowed(["dynaq"], ["CartPole-v1"], 2)
    assert [run.run_id for run in spec.runs()] == ["CartPole-v1/dynaq/0", "CartPole-v1/dynaq/1"]
    with pytest.raises(ExperimentError, match="no method 'ertsq'"):
        parse_spec(TINY).narrowed(["ertsq"])
    with pytest.raises(ExperimentError, match="--seeds must be between 1 and the spec's 3"):
        parse_spec(TINY).narrowed(n_seeds=4)


# ----------------------------------------------------------------------------------------------- the records
def test_a_run_records_everything_and_is_the_same_run_twice() -> None:
    run = next(r for r in parse_spec(TINY).runs() if r.run_id == "CartPole-v1/qlearning/1")
    first, second = execute_run(run), execute_run(run)
    assert first["lengths"] == second["lengths"] and first["evaluation"] == second["evaluation"]
    assert sum(first["lengths"]) <= 600 and len(first["evaluation"]) == 2
    assert first["definition_hash"] == run.definition_hash()
    provenance = first["provenance"]
    assert provenance["versions"]["sb3-ertsq"] and "commit" in provenance and "clean" in provenance
    assert first["timings"]["steps"] == 600 and first["timings"]["learn_seconds"] > 0


def test_run_writes_a_record_per_run_and_resumes_without_running_a_finished_one(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path)).narrowed(envs=["MountainCarEnv-v0"])
    out = tmp_path / "out"
    assert run_experiment(spec, out, log=quiet).ran == 9
    records = read_records(out)
    assert len(records) == 9 and all(len(r["lengths"]) == 4 for r in records.values())
    assert (out / "spec.yml").read_text() == spec.text and "done: 9 runs" in (out / "log.txt").read_text()
    stamp = (out / "records" / "MountainCarEnv-v0" / "dynaq" / "2.json").stat().st_mtime_ns
    (out / "records" / "MountainCarEnv-v0" / "qlearning" / "1.json").unlink()
    again = run_experiment(spec, out, log=quiet)
    assert (again.ran, again.skipped) == (1, 8)
    assert read_records(out)["MountainCarEnv-v0/qlearning/1"]["lengths"] == records["MountainCarEnv-v0/qlearning/1"]["lengths"]
    assert (out / "records" / "MountainCarEnv-v0" / "dynaq" / "2.json").stat().st_mtime_ns == stamp


def test_a_record_of_other_settings_or_a_damaged_one_is_refused_naming_the_file(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path)).narrowed(["qlearning"], ["MountainCarEnv-v0"], 1)
    out = tmp_path / "out"
    run_experiment(spec, out, log=quiet)
    changed = parse_spec(
        TINY.replace("hyperparams: defaults, label: Q-learning", "hyperparams: defaults, overrides: {gamma: 0.5}")
    )
    with pytest.raises(ExperimentError, match=r"qlearning/0.json holds run .* other settings .*gamma: 0.99 -> 0.5"):
        run_experiment(changed.narrowed(["qlearning"], ["MountainCarEnv-v0"], 1), out, log=quiet)
    record = out / "records" / "MountainCarEnv-v0" / "qlearning" / "0.json"
    # a record made when a constructor default was another is another run, though the spec's settings are the same
    made_before = json.loads(record.read_text())
    made_before["definition"]["arguments"]["initial_q_value"] = 1.0
    made_before["definition_hash"] = hash_definition(made_before["definition"])
    record.write_text(json.dumps(made_before))
    with pytest.raises(ExperimentError, match=r"other settings .*arguments initial_q_value: 1\.0 -> 0\.0"):
        run_experiment(spec, out, log=quiet)
    made_before["definition"]["seed"] = 5  # a definition that its hash does not match
    record.write_text(json.dumps(made_before))
    with pytest.raises(ExperimentError, match=r"0\.json is damaged: its run's definition does not match"):
        run_experiment(spec, out, log=quiet)
    record.write_text(record.read_text()[:50])
    with pytest.raises(ExperimentError, match=r"0\.json is damaged"):
        run_experiment(spec, out, log=quiet)
    other = parse_spec(TINY.replace("name: tiny", "name: other"))
    with pytest.raises(ExperimentError, match="holds the experiment 'tiny', not 'other'"):
        run_experiment(other, out, log=quiet)


def test_pack_is_byte_reproducible_and_reads_back_the_same_records(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path)).narrowed(envs=["MountainCarEnv-v0"], n_seeds=2)
    out = tmp_path / "out"
    run_experiment(spec, out, log=quiet)
    before = read_records(out)
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    path, count = pack(out)
    assert count == 6 and not list((out / "records").glob("**/*.json"))
    assert read_records(out) == before
    assert pack(copy)[0].read_bytes() == path.read_bytes()
    assert run_experiment(spec, out, log=quiet).ran == 0  # packed records count as finished
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(ExperimentError, match=r"records\.jsonl\.gz"):
        read_records(out)


def test_ctrl_c_keeps_the_finished_records_and_run_resumes(tmp_path: Path) -> None:
    spec = write_spec(tmp_path, TINY.replace("count: 3", "count: 12"))
    out = tmp_path / "out"
    command = [sys.executable, "-m", "sb3_ertsq.cli", "experiment", "run", str(spec), "--out", str(out), "--workers", "2"]
    command += ["--envs", "MountainCarEnv-v0"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 240
    while len(list(out.glob("records/*/*/*.json"))) < 3 and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=120)
    finished = read_records(out)  # every record there is whole
    if process.returncode == 0:  # the runs all ended before the signal came: nothing to resume
        assert len(finished) == 36
    else:
        assert process.returncode == 130, output
        assert 3 <= len(finished) < 36 and "run again to resume" in (out / "log.txt").read_text()
    resumed = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert f"{len(finished)} recorded already" in resumed.stdout
    assert len(read_records(out)) == 36


def test_the_cli_reports_a_bad_spec_as_a_usage_error(tmp_path: Path) -> None:
    from sb3_ertsq.cli import main

    spec = write_spec(tmp_path, TINY.replace("algo: qlearning,", "algo: nope,"))
    with pytest.raises(SystemExit) as exit_info:
        main(["experiment", "run", str(spec), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2


# ------------------------------------------------------------------------------------------------ dask
def _start(command: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with open(log, "wb") as handle:
        return subprocess.Popen(command, env=env, stdout=handle, stderr=subprocess.STDOUT, start_new_session=True)


@pytest.mark.slow
def test_a_dask_cluster_gives_the_same_records_and_survives_a_killed_worker(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    spec_text = TINY.replace("count: 3", "count: 6").replace("episodes: 4,", "episodes: 20,")
    spec = load_spec(write_spec(tmp_path, spec_text)).narrowed(envs=["MountainCarEnv-v0"])
    local = tmp_path / "local"
    run_experiment(spec, local, workers=2, log=quiet)
    scheduler_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    scheduler = _start(
        [*dask, "--scheduler-file", str(scheduler_file), "--port", "0", "--dashboard-address", ":0"], tmp_path / "s.log"
    )
    workers: list[subprocess.Popen[bytes]] = []
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        worker = [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny"]
        worker += ["--dashboard-address", ":0"]
        workers = [_start(worker, tmp_path / f"w{k}.log") for k in range(2)]
        out = tmp_path / "dask"
        command = [sys.executable, "-m", "sb3_ertsq.cli", "experiment", "run", str(write_spec(tmp_path, spec_text))]
        command += ["--out", str(out), "--envs", "MountainCarEnv-v0", "--scheduler", address]
        client = subprocess.Popen(
            command, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        deadline = time.monotonic() + 300
        while not list(out.glob("records/*/*/*.json")) and time.monotonic() < deadline and client.poll() is None:
            time.sleep(0.05)
        recorded_before_the_kill = len(list(out.glob("records/*/*/*.json")))
        os.kill(workers[0].pid, signal.SIGKILL)  # mid-run: the other worker takes its runs
        output, _ = client.communicate(timeout=600)
        assert client.returncode == 0, output
        assert 1 <= recorded_before_the_kill < 18
        dask_records, local_records = read_records(out), read_records(local)
        assert sorted(dask_records) == sorted(local_records) and len(dask_records) == 18
        for run_id, record in local_records.items():
            assert dask_records[run_id]["lengths"] == record["lengths"], run_id
            assert dask_records[run_id]["returns"] == record["returns"], run_id
        hosts = {r["provenance"]["pid"] for r in dask_records.values()}
        assert workers[1].pid in hosts  # the surviving worker ran runs (the killed one may have finished some)
    finally:
        for process in (*workers, scheduler):
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    process.kill()


# ---------------------------------------------------------------------------------------------- the report
@pytest.fixture(scope="module")
def reported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("report")
    spec = load_spec(write_spec(folder, TINY.replace("count: 3", "count: 5")))
    run_experiment(spec, folder / "out", workers=2, log=quiet)
    return folder / "out"


def test_the_report_pairs_seeds_and_adjusts_over_each_table(reported: Path) -> None:
    spec = parse_spec((reported / "spec.yml").read_text())
    envs = collect(spec, reported)
    car = envs["MountainCarEnv-v0"]
    tables = compare(spec, car, "qlearning")
    assert set(tables) == {"first_crossing", "auc", "final"}
    auc = {c.method: c for c in tables["auc"][2]}
    mine = np.array([np.mean(r["lengths"]) for r in car.by_method["dynaq"]])
    base = np.array([np.mean(r["lengths"]) for r in car.by_method["qlearning"]])
    expected = paired_difference(mine, base)
    assert auc["dynaq"].difference == expected
    assert auc["dynaq"].wins == int(np.sum(mine < base))
    assert auc["dynaq"].holm_p >= auc["dynaq"].difference.p_value
    cartpole = compare(spec, envs["CartPole-v1"], "qlearning")
    assert set(cartpole) == {"final", "evaluation"} and cartpole["evaluation"][1] is True


def test_report_writes_the_page_the_numbers_and_the_plots(reported: Path, tmp_path: Path) -> None:
    page = report_experiment(reported, tmp_path)
    text = page.read_text()
    assert "## MountainCarEnv-v0" in text and "## Across envs" in text and "paired against `qlearning`" in text
    numbers = json.loads((tmp_path / "report.json").read_text())
    assert numbers["envs"]["CartPole-v1"]["seeds"] == [0, 1, 2, 3, 4]
    for image in ("tiny_MountainCarEnv-v0_curves.png", "tiny_MountainCarEnv-v0_paired.png", "tiny_profiles.png"):
        assert (tmp_path / "img" / image).read_bytes()[:4] == b"\x89PNG"
    assert "tiny_CartPole-v1_curves.png" not in text  # a step budget has no per-episode curve


def test_the_report_refuses_tuning_seeds_unless_told(tmp_path: Path) -> None:
    text = TINY.replace("tuning_seeds: [7]", "tuning_seeds: [1]")
    spec = load_spec(write_spec(tmp_path, text)).narrowed(["qlearning", "dynaq"], ["MountainCarEnv-v0"], 2)
    run_experiment(spec, tmp_path / "out", log=quiet)
    with pytest.raises(ExperimentError, match=r"seeds \[1\], which the spec lists as tuning seeds"):
        report_experiment(tmp_path / "out", plots=False)
    assert report_experiment(tmp_path / "out", allow_tuning_seeds=True, plots=False).exists()


def test_the_report_leaves_out_seeds_a_method_lacks_and_says_so(reported: Path, tmp_path: Path) -> None:
    folder = tmp_path / "partial"
    shutil.copytree(reported, folder)
    (folder / "records" / "MountainCarEnv-v0" / "dynaq" / "3.json").unlink()
    text = report_experiment(folder, plots=False).read_text()
    assert "`dynaq` has no record yet for seeds 3" in text
    numbers = json.loads((folder / "report.json").read_text())
    assert numbers["envs"]["MountainCarEnv-v0"]["seeds"] == [0, 1, 2, 4]
    with pytest.raises(ExperimentError, match="not an experiment folder"):
        report_experiment(tmp_path)


def test_the_paired_plot_draws_a_point_outside_its_percentile_interval(reported: Path, tmp_path: Path) -> None:
    """A pooled first crossing's observed difference can lie outside its bootstrap percentile interval."""
    from sb3_ertsq.experiment.engine.figures import plot_paired
    from sb3_ertsq.experiment.engine.results import Comparison
    from sb3_ertsq.experiment.stats import PairedDifference

    spec = parse_spec((reported / "spec.yml").read_text())
    car = collect(spec, reported)["MountainCarEnv-v0"]
    outside = Comparison("dynaq", PairedDifference(-3.0, -2.0, 4.0, -1, 5, 0.5), 0.5, "no difference found", None)
    path = plot_paired(spec, car, {"first_crossing": ("t", False, [outside])}, "qlearning", tmp_path / "p.png")
    assert Path(path).read_bytes()[:4] == b"\x89PNG"


def test_code_state_ignores_the_committed_experiment_outputs(tmp_path):
    from sb3_ertsq.experiment.provenance import OUTPUTS, code_state

    def git(*args: str) -> None:
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / OUTPUTS / "spec").mkdir(parents=True)
    (tmp_path / OUTPUTS / "spec" / "log.txt").write_text("first\n")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "start")
    assert code_state(tmp_path)["clean"] is True
    (tmp_path / OUTPUTS / "spec" / "log.txt").write_text("first\nresumed\n")  # a run appends to its log
    assert code_state(tmp_path)["clean"] is True
    (tmp_path / "code.py").write_text("x = 2\n")
    state = code_state(tmp_path)
    assert state["clean"] is False and state["commit"] and len(str(state["commit"])) == 40
