"""`python -m avlib reproduce --smoke`: the whole chain (data, fit, dqn, bench, table2, report) at smoke size,
its stage record, skipping finished stages, and never mixing benchmark rows of old and new models."""
from __future__ import annotations

import dataclasses
import json
import os
import platform
from pathlib import Path

import pytest

from avlib.reproduce import STAGES, ReproduceError, make_plan, reproduce


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    plan = make_plan(True, out)
    lines: list[str] = []
    state = reproduce(plan, progress=False, log=lines.append)
    return plan, state, lines


def test_smoke_chain_runs_every_stage_and_the_benchmark_uses_the_models_it_trained(smoke_run):
    from avlib.study.store import load_results

    plan, state, lines = smoke_run
    assert list(state["stages"]) == list(STAGES)
    assert all(f"{s}: running" in "\n".join(lines) for s in STAGES)
    for kind in ("pca_lda.joblib", "pca_lr.joblib", "data.parquet"):
        assert (plan.models / "ssl" / kind).is_file()
    assert (plan.models / "dqn" / "dqn.pt").is_file()
    df = load_results(plan.bench)
    assert len(df) == plan.bench_poses * len(plan.bench_objects) * len(plan.policies)
    assert set(df["policy"]) == set(plan.policies) >= {"pca_lda", "pca_lr", "dqn"}
    assert (df["error"].fillna("").astype(str) == "").all()
    # the learned policies' models came from this run's training, not the committed ones
    meta = json.loads((plan.models / "ssl" / "pca_lda.json").read_text())
    assert meta["n_poses"] == plan.ssl_poses * len(plan.ssl_objects)
    from avlib.files import file_sha256
    from avlib.study.store import read_manifest

    used: dict = {}  # the model files the bench runs recorded as loaded
    for run in read_manifest(plan.bench)["runs"]:
        used.update(run.get("models") or {})
    for policy, f in (("pca_lda", plan.models / "ssl" / "pca_lda.joblib"),
                      ("pca_lr", plan.models / "ssl" / "pca_lr.joblib"), ("dqn", plan.models / "dqn" / "dqn.pt")):
        assert Path(used[policy]["path"]).resolve() == f.resolve() and used[policy]["sha256"] == file_sha256(f)
    assert (plan.figures / "fig10.png").is_file() and (plan.bench / "comparison.md").is_file()
    assert (plan.bench / "trials.parquet").is_file()
    record = json.loads(plan.state.read_text())
    assert record["stages"]["bench"]["summary"]["rows"] == len(df)
    # each stage records the machine its wall time was measured on
    for s in STAGES:
        m = record["stages"][s]["machine"]
        assert m["cpus_usable"] == len(os.sched_getaffinity(0)) and m["cpu_count"] == os.cpu_count()
        assert m["python"] == platform.python_version() and m["cpu"]


def test_describe_machine_names_cpu_ids_counts_platform_and_python():
    from avlib.reproduce import describe_machine

    m = {"cpu": "AMD EPYC", "cpu_id": "family 26 model 2 stepping 1", "cpus_usable": 1, "cpu_count": 2,
         "platform": "Linux-x", "python": "3.11.7"}
    assert describe_machine(m) == "AMD EPYC (family 26 model 2 stepping 1), 1 of 2 logical CPUs, Linux-x, Python 3.11.7"
    assert describe_machine({**m, "cpu": "", "cpu_id": ""}).startswith("unknown CPU, 1 of 2 logical CPUs")


def test_a_rerun_skips_finished_stages_and_adds_no_rows(smoke_run):
    from avlib.study.store import load_results

    plan, _, _ = smoke_run
    before = load_results(plan.bench)
    lines: list[str] = []
    reproduce(plan, progress=False, log=lines.append)
    text = "\n".join(lines)
    for s in STAGES[:-1]:
        assert f"{s}: finished before" in text, text
    record = json.loads(plan.state.read_text())["stages"]
    assert record["bench"]["inputs"]["dqn.pt"] == record["table2"]["inputs"]["dqn.pt"] is not None
    assert "report: running" in text
    assert len(load_results(plan.bench)) == len(before)


def test_retrained_models_never_mix_with_stored_benchmark_rows(smoke_run):
    from avlib.files import file_sha256

    plan, _, _ = smoke_run
    model = plan.models / "ssl" / "pca_lda.joblib"
    before = file_sha256(model)
    more = dataclasses.replace(plan, ssl_poses=plan.ssl_poses + 1)  # new data -> refit -> other models
    lines: list[str] = []
    with pytest.raises(ReproduceError, match="move .* aside"):
        reproduce(more, progress=False, log=lines.append)
    assert not any("running" in x for x in lines) and file_sha256(model) == before  # refused before any work
    # new data alone is allowed; the stages that read it are then stale, so a later full run refuses too
    reproduce(more, ("data",), progress=False, log=lines.append)
    record = json.loads(plan.state.read_text())["stages"]
    assert "data" in record and not {"fit", "bench", "report"} & set(record)
    with pytest.raises(ReproduceError, match="would train them again \\(fit\\)"):
        reproduce(more, progress=False, log=lines.append)


def test_a_deleted_output_runs_its_stage_and_what_reads_it_again(smoke_run):
    plan, _, _ = smoke_run
    more = dataclasses.replace(plan, ssl_poses=plan.ssl_poses + 1)  # the record of the previous test
    (plan.bench / "trials.parquet").unlink()
    lines: list[str] = []
    reproduce(more, ("dqn", "table2", "report"), progress=False, log=lines.append)
    text = "\n".join(lines)
    assert "dqn: finished before" in text and "table2: running" in text and "report: running" in text
    assert (plan.bench / "trials.parquet").is_file()


def test_reproduce_command_line_errors(tmp_path, capsys):
    from avlib.cli import main

    assert main(["reproduce", "--smoke", "--out", str(tmp_path), "--stages", "data,bogus"]) == 2
    assert "unknown stage(s) bogus" in capsys.readouterr().err
    assert main(["reproduce", "--smoke", "--out", str(tmp_path), "--workers", "0"]) == 2
    assert not (tmp_path / "reproduce.json").exists()


def test_the_full_size_chain_trains_the_committed_q_networks_seed(tmp_path, monkeypatch):
    """The committed Q-networks (results/models, not $AVLIB_MODELS) were trained with the DQN seed chosen on the
    training objects (C29), and the full-size chain's dqn stage hands that seed to train_dqn, so `reproduce`
    rebuilds the model in use, not another seed's."""
    import avlib.learning.dqn as dqn_mod
    import avlib.learning.gym_env as gym_mod
    from avlib.paths import RESULTS_DIR
    from avlib.policies.models import DQN_SEED
    from avlib.reproduce import run_stage

    for kind in ("dqn", "dqn_double"):
        meta = json.loads((RESULTS_DIR / "models" / kind / "dqn.json").read_text())
        assert meta["seed"] == DQN_SEED, kind
    seen: dict = {}

    class NoEnv:
        def __init__(self, objects, max_moves):
            pass

        def close(self):
            pass

    def fake_train(env, episodes, seed, out_dir, log=None):
        seen.update(episodes=episodes, seed=seed)
        return None, [{"success": True, "return": 4.0, "moves": 1}] * 100

    monkeypatch.setattr(gym_mod, "ActiveVisionEnv", NoEnv)
    monkeypatch.setattr(dqn_mod, "train_dqn", fake_train)
    monkeypatch.setattr(dqn_mod, "curve_summary", lambda rows: {"n": len(rows)})
    plan = make_plan(False, tmp_path)
    run_stage("dqn", plan, progress=False)
    assert seen["seed"] == DQN_SEED
    assert seen["episodes"] == 1300


def test_a_resumed_stage_counts_the_seconds_of_every_segment(tmp_path, monkeypatch):
    """A stage's recorded seconds add up its segments: one stopped by Ctrl-C (recorded exactly at the interrupt,
    not at the last heartbeat), one killed outright (what the heartbeat last wrote) and the one that finishes it;
    another stage running in between does not erase them; other parameters do not inherit them."""
    import time

    import avlib.reproduce as rp

    plan = make_plan(True, tmp_path)
    killed: list[str] = []

    def interrupted(stage, plan, progress):
        time.sleep(0.3)
        raise KeyboardInterrupt

    def beat_then_snapshot(stage, plan, progress):
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 20:  # until the heartbeat has written at least 0.5 s of this segment
            rec = json.loads(plan.state.read_text())["running"][stage]
            if rec["seconds"] >= 0.5:
                killed.append(plan.state.read_text())  # the record a SIGKILL now would leave
                break
            time.sleep(0.01)
        raise RuntimeError("stop")

    monkeypatch.setattr(rp, "HEARTBEAT_S", 60.0)  # no heartbeat during the first segment: only the interrupt
    monkeypatch.setattr(rp, "run_stage", interrupted)
    with pytest.raises(KeyboardInterrupt):
        reproduce(plan, ("data",), progress=False, log=lambda s: None)
    first = json.loads(plan.state.read_text())["running"]["data"]
    assert first["segments"] == [] and first["seconds"] >= 0.3

    monkeypatch.setattr(rp, "HEARTBEAT_S", 0.02)
    monkeypatch.setattr(rp, "run_stage", beat_then_snapshot)
    with pytest.raises(RuntimeError):
        reproduce(plan, ("data",), progress=False, log=lambda s: None)
    plan.state.write_text(killed[0])
    second = json.loads(killed[0])["running"]["data"]
    assert second["segments"] == [first["seconds"]] and second["seconds"] >= 0.5

    monkeypatch.setattr(rp, "run_stage", lambda stage, plan, progress: (time.sleep(0.1), {})[1])
    reproduce(plan, ("dqn",), progress=False, log=lambda s: None)  # another stage runs and finishes in between
    lines: list[str] = []
    state = reproduce(plan, ("data",), progress=False, log=lines.append)
    done = state["stages"]["data"]
    assert done["segments"] == 3 and state["running"] == {}
    assert done["seconds_last_segment"] >= 0.1
    assert abs(done["seconds"] - (first["seconds"] + second["seconds"] + done["seconds_last_segment"])) <= 0.11
    assert done["seconds"] >= 0.9
    assert any("resumed" in s for s in lines)
    inputs = rp._fingerprints("data", plan)
    assert rp._earlier_segments({**second, "params": {"other": 1}}, plan.params("data"), inputs) == []
    assert rp._earlier_segments({**second, "inputs": {"x": "1"}}, plan.params("data"), inputs) == []


def test_a_failing_record_write_in_the_heartbeat_warns_once_and_never_hides_the_stages_error(tmp_path,
                                                                                            monkeypatch):
    import time

    import avlib.reproduce as rp

    plan = make_plan(True, tmp_path)
    real = rp.atomic_write
    calls = {"n": 0}

    def flaky(path, write, **kw):
        calls["n"] += 1
        if calls["n"] > 2:  # the record's first writes work, every later one fails (disk full)
            raise OSError(28, "No space left on device")
        return real(path, write, **kw)

    def stage_fails(stage, plan, progress):
        time.sleep(0.2)
        raise ReproduceError("the stage's own message")

    monkeypatch.setattr(rp, "HEARTBEAT_S", 0.02)
    monkeypatch.setattr(rp, "atomic_write", flaky)
    monkeypatch.setattr(rp, "run_stage", stage_fails)
    lines: list[str] = []
    with pytest.raises(ReproduceError, match="the stage's own message"):
        reproduce(plan, ("data",), progress=False, log=lines.append)
    warnings = [s for s in lines if "could not update the stage record" in s]
    assert len(warnings) == 1 and "No space left" in warnings[0]


def test_an_interrupted_benchmark_is_not_resumed_with_other_models(tmp_path, monkeypatch):
    """The benchmark stopped half-way; then the model files were replaced by hand: resuming it would mix rows of
    two sets of models in one store, so reproduce refuses."""
    import avlib.reproduce as rp

    plan = make_plan(True, tmp_path)
    for f in ("ssl/pca_lda.joblib", "ssl/pca_lr.joblib", "dqn/dqn.pt"):
        (plan.models / f).parent.mkdir(parents=True, exist_ok=True)
        (plan.models / f).write_bytes(b"model A")

    def interrupted(stage, plan, progress):
        raise KeyboardInterrupt

    monkeypatch.setattr(rp, "run_stage", interrupted)
    monkeypatch.setattr(rp, "_stored_learned_rows", lambda folder: 10)
    with pytest.raises(KeyboardInterrupt):
        reproduce(plan, ("bench",), progress=False, log=lambda s: None)
    (plan.models / "dqn" / "dqn.pt").write_bytes(b"model B")
    with pytest.raises(ReproduceError, match="model files changed"):
        reproduce(plan, ("bench",), progress=False, log=lambda s: None)
