"""Benchmark: pose sets, task grid, resumable crash-safe store, executors, manifest (fake episode functions)."""
from __future__ import annotations

import dataclasses
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import _fake_episode as fe
import pandas as pd
import pytest

from avlib.config import ViewsphereConfig, paper
from avlib.sim.objects import PROCEDURAL_POSES
from avlib.study import executors, store
from avlib.study.runner import progress_summary, run_benchmark
from avlib.study.store import DuplicateResultsError, IncompatibleResultsError, ResultsLockedError, load_results
from avlib.study.tasks import Task, episode_seed, make_tasks, pose_set, pose_shares

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent


def _tasks(n=6, policies="random,brick"):
    return make_tasks("prism_6x6x6,prism_20x6x5", n, policies)


def _parts(d):
    return sorted(Path(d).glob("part-*.parquet"))


# ------------------------------------------------------------------------------------------------ pose sets
@pytest.mark.parametrize("oid", list(PROCEDURAL_POSES))
def test_pose_set_counts_grid_first_then_random_in_range(oid):
    ps = pose_set(oid, 100)
    poses = PROCEDURAL_POSES[oid][0]
    assert len(ps) == 100 and [p.pose_number for p in ps] == list(range(100))
    shares = [sum(p.pose_index == i for p in ps) for i in range(len(poses))]
    assert shares == pose_shares(len(poses), 100) and sum(shares) == 100 and max(shares) - min(shares) <= 1
    for i, sp in enumerate(poses):
        yaws = [p.yaw_deg for p in ps if p.pose_index == i]
        grid = list(range(int(sp.yaw_min), int(sp.yaw_max), 45))
        assert yaws[:len(grid)] == grid
        assert all(y == int(y) and sp.yaw_min <= y <= sp.yaw_max for y in yaws)
        assert len(set(yaws[len(grid):])) > 5  # random part


def test_pose_set_examples_and_small_n():
    ps = pose_set("prism_6x6x6", 100)  # 0-89: 0, 45, then 98 random integers in [0, 89]
    assert [p.yaw_deg for p in ps[:2]] == [0.0, 45.0]
    assert min(p.yaw_deg for p in ps[2:]) >= 0 and max(p.yaw_deg for p in ps[2:]) <= 89
    assert pose_shares(3, 100) == [34, 33, 33] and pose_shares(2, 5) == [3, 2] and pose_shares(3, 1) == [1, 0, 0]
    p3 = pose_set("prism_20x6x5", 100)
    assert [p.yaw_deg for p in p3[:5]] == [0, 45, 90, 135, p3[4].yaw_deg] and p3[34].pose_index == 1
    assert [p.yaw_deg for p in p3[34:38]] == [0, 45, 90, 135]
    assert [(p.pose_index, p.yaw_deg) for p in pose_set("prism_20x6x5", 4)] == [(0, 0), (0, 45), (1, 0), (2, 0)]
    assert pose_set("prism_6x6x6", 0) == []
    with pytest.raises(ValueError):
        pose_set("prism_6x6x6", 5, seed=-1)
    with pytest.raises(Exception, match="unknown object"):
        pose_set("no_such_object", 5)


def test_pose_set_reproducible_seeded_and_policy_independent():
    assert pose_set("door_handle", 50, seed=3) == pose_set("door_handle", 50, seed=3)
    a, b = pose_set("door_handle", 50, seed=0), pose_set("door_handle", 50, seed=1)
    assert a[:8] == b[:8] and [p.yaw_deg for p in a[8:]] != [p.yaw_deg for p in b[8:]]  # grid equal, rest differs
    assert pose_set("gasket", 20)[4:] != pose_set("cinder_block", 20)[4:]
    tasks = make_tasks(["prism_10x8x4"], 10, ["random", "brick", "bfs"], seed=2)
    by_policy = {p: [(t.object, t.pose_index, t.pose_number, t.yaw_deg) for t in tasks if t.policy == p]
                 for p in ("random", "brick", "bfs")}
    assert by_policy["random"] == by_policy["brick"] == by_policy["bfs"]
    assert by_policy["random"] == [(p.object, p.pose_index, p.pose_number, p.yaw_deg)
                                   for p in pose_set("prism_10x8x4", 10, seed=2)]


def test_pose_set_ycb(ycb_root, monkeypatch):
    monkeypatch.setenv("AVLIB_YCB_ROOT", str(ycb_root))
    mug, box = pose_set("025_mug", 100), pose_set("003_cracker_box", 100)  # 0-89 and 0-359
    assert [p.yaw_deg for p in mug[:2]] == [0, 45] and all(0 <= p.yaw_deg <= 89 for p in mug)
    assert [p.yaw_deg for p in box[:8]] == list(range(0, 360, 45)) and max(p.yaw_deg for p in box) <= 359
    assert len(make_tasks("paper12", 2, "random")) == 24


def test_task_grid_keys_and_seeds():
    tasks = _tasks(6)
    assert len(tasks) == 2 * 6 * 2 and len({t.key for t in tasks}) == len(tasks)
    assert tasks[0].key == "prism_6x6x6|0|random" and tasks[1].key == "prism_6x6x6|0|brick"
    assert len({t.seed for t in tasks}) == len(tasks) and all(0 <= t.seed < 2 ** 63 for t in tasks)
    assert tasks == _tasks(6) and [t.seed for t in make_tasks("prism_6x6x6", 6, "random", seed=1)] != \
        [t.seed for t in tasks if t.object == "prism_6x6x6" and t.policy == "random"]
    assert tasks[0].seed == episode_seed(0, "prism_6x6x6", 0, "random")
    assert len(make_tasks(["prism_6x6x6", "prism_6x6x6"], 3, "random,random")) == 3  # de-duplicated
    with pytest.raises(ValueError):
        make_tasks("prism_6x6x6", 3, "a|b")
    with pytest.raises(dataclasses.FrozenInstanceError):
        tasks[0].seed = 1


# ------------------------------------------------------------------------------------------------ runner, store
def test_rows_task_fields_json_columns_and_summary(tmp_path):
    tasks = _tasks(4)
    df = run_benchmark(tasks, tmp_path, episode_fn=fe.fake_episode, progress=False)
    assert len(df) == len(tasks) and list(df.columns[:7]) == list(store.TASK_COLUMNS)
    assert list(df[["object", "pose_number", "policy"]].itertuples(index=False)) == \
        sorted((t.object, t.pose_number, t.policy) for t in tasks)
    t = tasks[5]
    r = df[df.key == t.key].iloc[0]
    assert (r.object, r.pose_index, r.pose_number, r.yaw_deg, r.policy, r.seed) == \
        (t.object, t.pose_index, t.pose_number, t.yaw_deg, t.policy, t.seed)
    exp = fe.fake_episode(t, paper())
    assert r.path == exp["path"] and r.render_s == pytest.approx(list(exp["render_s"])) and r.versions == {"fake": "1"}
    assert r.steps == exp["steps"] and r.n_views == len(exp["path"]) and r.error == "" and r.radius == 0.4
    raw = load_results(tmp_path, decode=False)
    assert isinstance(raw.path[0], str) and json.loads(raw.path[0]) == df.path[0]
    s = progress_summary(df, tasks + make_tasks("prism_6x6x6", 4, "heuristic2d"))
    assert s.loc["random", "done"] == 8 and s.loc["random", "success"] == df[df.policy == "random"].success.sum()
    assert s.loc["heuristic2d", "remaining"] == 4 and s.loc["brick", "remaining"] == 0
    assert progress_summary(load_results(tmp_path / "empty")).empty


def test_resume_subset_then_all_runs_only_missing(tmp_path):
    tasks, calls = _tasks(6), []

    def counting(task, config):
        calls.append(task.key)
        return fe.fake_episode(task, config)

    run_benchmark(tasks[::3], tmp_path, episode_fn=counting, progress=False, chunk_size=2)
    first = load_results(tmp_path)
    assert len(calls) == len(tasks[::3]) and len(_parts(tmp_path)) == 1  # merged at the end
    df = run_benchmark(tasks, tmp_path, episode_fn=counting, progress=False, chunk_size=2)
    assert len(calls) == len(tasks) and sorted(calls) == sorted(t.key for t in tasks)
    assert len(df) == len(tasks) and df.key.is_unique and set(df.key) == {t.key for t in tasks}
    pd.testing.assert_frame_equal(df[df.key.isin(first.key)].reset_index(drop=True), first)
    run_benchmark(tasks, tmp_path, episode_fn=counting, progress=False)  # nothing left to do
    assert len(calls) == len(tasks) and store.pending_tasks(tasks, tmp_path) == []
    assert len(store.read_manifest(tmp_path)["runs"]) == 3


def test_raising_episode_gives_failure_rows_and_the_run_carries_on(tmp_path):
    tasks = _tasks(6)
    df = run_benchmark(tasks, tmp_path, episode_fn=fe.flaky_episode, progress=False)
    assert len(df) == len(tasks)
    bad = df[df.pose_number % 3 == 0]
    assert len(bad) == 8 and not bad.success.any() and (bad.steps == 6).all()
    assert all(e == f"ValueError: boom on {k}" for e, k in zip(bad.error, bad.key))
    assert all("Traceback" in tb for tb in bad.traceback)
    good = df[df.pose_number % 3 != 0]
    assert (good.error == "").all() and list(good.steps) == [fe.fake_episode(t, paper())["steps"]
                                                              for t in sorted((t for t in tasks if t.pose_number % 3),
                                                              key=lambda t: (t.object, t.pose_number, t.policy))]
    assert progress_summary(df).loc["random", "errors"] == 4
    df2 = run_benchmark(tasks[:2], tmp_path / "nd", episode_fn=fe.not_a_dict, progress=False)
    assert df2.error.str.startswith("TypeError: the episode function returned int").all()


def test_serial_and_process_give_identical_tables(tmp_path):
    tasks = _tasks(5)
    a = run_benchmark(tasks, tmp_path / "s", episode_fn=fe.flaky_episode, progress=False)
    b = run_benchmark(tasks, tmp_path / "p", episode_fn=fe.flaky_episode, executor="process", workers=2,
                      progress=False, chunk_size=3)
    pd.testing.assert_frame_equal(a.drop(columns="traceback"), b.drop(columns="traceback"))


def test_process_workers_reuse_state_with_one_thread(tmp_path):
    tasks, before = make_tasks("prism_6x6x6", 12, "random"), os.environ.get("OMP_NUM_THREADS")
    df = run_benchmark(tasks, tmp_path, episode_fn=fe.pid_episode, executor="process", workers=2, progress=False)
    assert df.pid.nunique() <= 2 and df.calls.max() >= 6 and (df.omp == "1").all() and os.getpid() not in set(df.pid)
    assert os.environ.get("OMP_NUM_THREADS") == before  # the parent's environment is restored
    with pytest.raises(ValueError, match="picklable"):
        run_benchmark(tasks, tmp_path / "x", episode_fn=lambda t, c: {}, executor="process", progress=False)
    with pytest.raises(ValueError, match="unknown executor"):
        run_benchmark(tasks, tmp_path / "x", episode_fn=fe.fake_episode, executor="threads", progress=False)


def test_worker_crash_is_isolated_and_recorded(tmp_path):
    tasks = make_tasks("prism_6x6x6", 6, "random,brick")
    df = run_benchmark(tasks, tmp_path, episode_fn=fe.crash_episode, executor="process", workers=2, progress=False)
    assert len(df) == len(tasks) and df.key.is_unique
    crashed = df[df.error.str.startswith("WorkerCrash")]
    assert set(crashed.pose_number) == {1} and len(crashed) == 2 and (crashed.steps == 6).all()
    ok = df[df.pose_number != 1].reset_index(drop=True)
    clean = run_benchmark([t for t in tasks if t.pose_number != 1], tmp_path / "c", episode_fn=fe.fake_episode,
                          progress=False)
    pd.testing.assert_frame_equal(ok.drop(columns=[c for c in ok if c not in clean]), clean, check_dtype=False)


def test_a_pool_that_breaks_between_waits_is_handled_like_a_crash(tmp_path, monkeypatch):
    """A worker may die after one wait and before the next submit: the pool then refuses the submit
    (BrokenProcessPool from submit, not from a future). The refused unit never ran and waits its turn, the unit
    that was running when the pool broke is retried alone, and every task gets exactly its normal row."""
    import concurrent.futures
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    from avlib.study.executors import run_one

    pools = []

    class BreakingPool:  # runs units in this process; the first pool breaks on its second unit
        def __init__(self, max_workers, mp_context=None, initializer=None, initargs=()):
            self.fn, self.cfg = pickle.loads(initargs[0]), pickle.loads(initargs[1])
            self.n, self.broken, self.first = 0, False, not pools
            pools.append(self)

        def submit(self, fn, unit):
            if self.broken:
                raise BrokenProcessPool("a child process terminated abruptly")
            self.n += 1
            f = Future()
            if self.first and self.n == 2:
                self.broken = True
                f.set_exception(BrokenProcessPool("a child process terminated abruptly"))
            else:
                f.set_result([run_one(self.fn, self.cfg, t) for t in unit])
            return f

        def shutdown(self, wait=True, cancel_futures=False):
            pass

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", BreakingPool)
    tasks = make_tasks("prism_6x6x6", 6, "random,brick")
    df = run_benchmark(tasks, tmp_path / "p", episode_fn=fe.fake_episode, executor="process", workers=2,
                       progress=False)
    assert len(pools) >= 2 and pools[0].broken and pools[0].n == 2  # the third submit was refused
    clean = run_benchmark(tasks, tmp_path / "s", episode_fn=fe.fake_episode, progress=False)
    assert len(df) == len(tasks) and df.key.is_unique and not df.error.astype(bool).any()
    pd.testing.assert_frame_equal(df.sort_values("key").reset_index(drop=True)[list(clean)],
                                  clean.sort_values("key").reset_index(drop=True), check_dtype=False)


KILL_DRIVER = """
import sys
import _fake_episode as fe
from avlib.study import make_tasks, run_benchmark
tasks = make_tasks("prism_6x6x6,prism_20x6x5", 12, "random,brick")
run_benchmark(tasks, sys.argv[1], executor="process", workers=2, episode_fn=fe.slow_episode, chunk_size=3,
              flush_s=0.5, progress=False)
"""


def test_kill_and_resume_gives_exactly_one_row_per_task(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), str(ROOT)]), "AVLIB_FAKE_SLEEP": "0.12"}
    cmd = [sys.executable, "-c", KILL_DRIVER, str(out)]
    for _ in range(2):  # SIGKILL the whole process group once 2 new chunks exist, twice in a row
        kill_at = len(_parts(out)) + 2
        p = subprocess.Popen(cmd, env=env, start_new_session=True, stderr=subprocess.PIPE)
        t0 = time.monotonic()
        while len(_parts(out)) < kill_at and p.poll() is None and time.monotonic() - t0 < 60:
            time.sleep(0.01)
        assert p.poll() is None, p.stderr.read().decode()[-2000:]
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        p.stderr.close()
        assert kill_at <= len(load_results(out)) < 48
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    tasks = make_tasks("prism_6x6x6,prism_20x6x5", 12, "random,brick")
    df = load_results(out)
    assert len(df) == len(tasks) and df.key.is_unique and set(df.key) == {t.key for t in tasks}
    clean = run_benchmark(tasks, tmp_path / "clean", episode_fn=fe.fake_episode, progress=False)
    pd.testing.assert_frame_equal(df, clean)
    assert not list(out.glob(".*.tmp")) and len(_parts(out)) == 1
    runs = store.read_manifest(out)["runs"]
    assert len(runs) == 3 and runs[0]["finished"] is None and runs[-1]["status"] == "complete"


def test_load_results_dedupes_defensively(tmp_path):
    tasks = _tasks(3)
    run_benchmark(tasks, tmp_path, episode_fn=fe.fake_episode, progress=False)
    (part,) = _parts(tmp_path)
    shutil.copy(part, tmp_path / "part-copy.parquet")  # an exact duplicate chunk
    with pytest.warns(UserWarning, match="exact duplicate"):
        df = load_results(tmp_path)
    assert len(df) == len(tasks) and df.key.is_unique
    (tmp_path / "part-copy.parquet").unlink()
    row = {**fe.fake_episode(tasks[0], paper()), **tasks[0].fields(), "steps": 99}
    store._write_table(tmp_path, store._rows_table([executors.run_one(lambda t, c: row, paper(), tasks[0])]))
    with pytest.raises(DuplicateResultsError, match="differing rows"):
        load_results(tmp_path)
    with pytest.warns(UserWarning, match="keeping the first"):
        assert load_results(tmp_path, strict=False).key.is_unique


def test_merge_killed_before_cleanup_cannot_duplicate(tmp_path, monkeypatch):
    tasks = _tasks(4)
    run_benchmark(tasks, tmp_path, episode_fn=fe.fake_episode, progress=False, chunk_size=2, compact_at_end=False)
    n = len(_parts(tmp_path))
    assert n == len(tasks) // 2
    monkeypatch.setattr(store, "_cleanup", lambda d: None)  # "killed" after writing the merged file
    store.compact(tmp_path)
    monkeypatch.undo()
    assert len(_parts(tmp_path)) == n + 1
    df = load_results(tmp_path)  # no duplicate warning: the superseded chunks are ignored
    assert len(df) == len(tasks) and df.key.is_unique
    run_benchmark(tasks, tmp_path, episode_fn=fe.fake_episode, progress=False)  # restart cleans up
    assert len(_parts(tmp_path)) == 1 and len(load_results(tmp_path)) == len(tasks)


def test_compaction_keeps_every_file_under_the_size_limit(tmp_path):
    tasks = _tasks(6)
    run_benchmark(tasks, tmp_path, episode_fn=fe.fake_episode, progress=False, chunk_size=2, compact_at_end=False)
    chunks = _parts(tmp_path)
    limit = 2 * max(p.stat().st_size for p in chunks) + 1  # room for two chunks per merged file
    store.compact(tmp_path, max_bytes=limit)
    merged = _parts(tmp_path)
    assert 1 < len(merged) < len(chunks)
    assert all(p.stat().st_size <= limit for p in merged)
    df = load_results(tmp_path)
    assert len(df) == len(tasks) and df.key.is_unique
    store.compact(tmp_path)  # the default limit: one file again
    assert len(_parts(tmp_path)) == 1 and len(load_results(tmp_path)) == len(tasks)


def test_host_info_names_the_first_processor_of_proc_cpuinfo():
    """The model name, family, model and stepping are the first processor entry's (not its "model name" line taken
    for "model"), and the CPU counts are this process's."""
    import re
    from pathlib import Path

    from avlib.study.store import host_info

    h = host_info()
    assert h["cpu_count"] == os.cpu_count() and h["cpus_usable"] == len(os.sched_getaffinity(0))
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").is_file() else ""
    first = text.split("\n\n")[0]
    fields = dict(re.findall(r"^(model name|cpu family|model|stepping)\s*:\s*(.*?)\s*$", first, re.M))
    if "model name" in fields:
        assert h["cpu"] == fields["model name"]
    want = " ".join(f"{k.split()[-1]} {fields[k]}" for k in ("cpu family", "model", "stepping") if k in fields)
    assert h["cpu_id"] == want
    if "cpu family" in fields:
        assert re.fullmatch(r"family \S+ model \S+ stepping \S+", h["cpu_id"])


def test_manifest_and_refusal_to_mix(tmp_path):
    tasks = _tasks(3)
    run_benchmark(tasks, tmp_path, episode_fn=fe.fake_episode, progress=False)
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["config"] == json.loads(json.dumps(dataclasses.asdict(paper())))
    assert man["grid"] == {"seed": 0, "n_poses": 3, "objects": ["prism_6x6x6", "prism_20x6x5"],
                           "policies": ["random", "brick"]}
    assert man["code_version"]["avlib"] and man["code_version"]["git"]
    assert set(man["packages"]) >= {"numpy", "pandas", "pyarrow", "pybullet", "open3d"}
    assert man["packages"]["numpy"] and man["host"]["cpu_count"] >= 1 and man["started"] <= man["finished"]
    assert isinstance(man["host"]["cpu"], str) and man["host"]["cpu"]  # the processor (or "unknown")
    assert man["episode_fn"] == "_fake_episode:fake_episode" and man["runs"][0]["status"] == "complete"
    other = paper().with_(viewsphere=ViewsphereConfig(radius=0.5))
    with pytest.raises(IncompatibleResultsError, match="new --out folder"):
        run_benchmark(tasks, tmp_path, config=other, episode_fn=fe.fake_episode, progress=False)
    with pytest.raises(IncompatibleResultsError, match="grid seed"):
        run_benchmark(make_tasks("prism_6x6x6", 3, "random", seed=1), tmp_path, episode_fn=fe.fake_episode,
                      progress=False)
    with pytest.raises(IncompatibleResultsError, match="n_poses"):
        run_benchmark(make_tasks("prism_6x6x6", 4, "random"), tmp_path, episode_fn=fe.fake_episode, progress=False)
    with pytest.raises(IncompatibleResultsError, match="episode function"):
        run_benchmark(tasks, tmp_path, episode_fn=fe.flaky_episode, progress=False)
    moved = [dataclasses.replace(tasks[0], yaw_deg=7.0)]  # e.g. the pose-set code changed
    with pytest.raises(IncompatibleResultsError, match="stored with other"):
        run_benchmark(moved, tmp_path, episode_fn=fe.fake_episode, progress=False)
    assert len(load_results(tmp_path)) == len(tasks)  # nothing was written
    df = run_benchmark(make_tasks("prism_6x6x6", 3, "random,dqn"), tmp_path, episode_fn=fe.fake_episode,
                       progress=False)  # a new policy, same grid: allowed
    assert len(df) == len(tasks) + 3 and store.read_manifest(tmp_path)["grid"]["policies"] == ["random", "brick", "dqn"]
    df = run_benchmark(make_tasks("gasket", 3, "random"), tmp_path, config=other, episode_fn=fe.fake_episode,
                       progress=False, force=True)
    assert len(df) == len(tasks) + 6 and store.read_manifest(tmp_path)["runs"][-1]["forced"]
    assert store.read_manifest(tmp_path)["runs"][-1]["config"]["viewsphere"]["radius"] == 0.5
    shutil.copy(_parts(tmp_path)[0], tmp_path / "orphan")
    (tmp_path / "m2").mkdir()
    shutil.copy(tmp_path / "orphan", tmp_path / "m2" / "part-x.parquet")
    with pytest.raises(IncompatibleResultsError, match="no manifest"):
        run_benchmark(tasks, tmp_path / "m2", episode_fn=fe.fake_episode, progress=False)


def test_the_manifest_records_the_models_of_learned_rows_and_refuses_another(tmp_path, monkeypatch):
    """A learned policy's rows name the model file they were made with (path, sha256); rows of a retrained model
    are not mixed with them (the heuristics, which have no model, are not affected)."""
    import hashlib

    models = tmp_path / "models"
    (models / "dqn").mkdir(parents=True)
    (models / "dqn" / "dqn.pt").write_bytes(b"first")
    monkeypatch.setenv("AVLIB_MODELS", str(models))
    out = tmp_path / "out"
    run_benchmark(make_tasks("prism_6x6x6", 3, "random,dqn"), out, episode_fn=fe.fake_episode, progress=False)
    rec = store.read_manifest(out)["runs"][0]["models"]
    from avlib.policies.models import model_files

    (models / "ssl").mkdir()
    (models / "ssl" / "pca_lda.joblib").write_bytes(b"pca")  # a self-supervised model; dqn_double not trained
    assert model_files(["random", "pca_lda", "dqn_double", "pca_lda"]) == {
        "pca_lda": {"path": str(models / "ssl" / "pca_lda.joblib"), "sha256": hashlib.sha256(b"pca").hexdigest()}}
    assert rec == {"dqn": {"path": str(models / "dqn" / "dqn.pt"), "sha256": hashlib.sha256(b"first").hexdigest()}}
    (models / "dqn" / "dqn.pt").write_bytes(b"retrained")
    with pytest.raises(IncompatibleResultsError, match="dqn rows were made with another model"):
        run_benchmark(make_tasks("prism_20x6x5", 3, "dqn"), out, episode_fn=fe.fake_episode, progress=False)
    df = run_benchmark(make_tasks("prism_20x6x5", 3, "random"), out, episode_fn=fe.fake_episode, progress=False)
    assert len(df) == 9 and "models" not in store.read_manifest(out)["runs"][-1]
    empty = tmp_path / "empty"  # a run that recorded the first model but saved no dqn row refuses nothing
    run_benchmark(make_tasks("prism_6x6x6", 3, "random"), empty, episode_fn=fe.fake_episode, progress=False)
    man = store.read_manifest(empty)
    man["runs"][0]["models"] = rec
    (empty / "manifest.json").write_text(json.dumps(man))
    assert len(run_benchmark(make_tasks("prism_6x6x6", 3, "dqn"), empty, episode_fn=fe.fake_episode,
                             progress=False)) == 6


def test_lock_refuses_a_concurrent_run(tmp_path):
    with store._locked(tmp_path):
        with pytest.raises(ResultsLockedError, match="another avlib bench run"):
            run_benchmark(_tasks(2), tmp_path, episode_fn=fe.fake_episode, progress=False)


def test_progress_bar_on_and_off(tmp_path, capsys):
    run_benchmark(_tasks(2), tmp_path / "a", episode_fn=fe.fake_episode, progress=False)
    cap = capsys.readouterr()
    assert cap.err == "" and cap.out == ""
    run_benchmark(_tasks(3)[:5], tmp_path / "b", episode_fn=fe.fake_episode, progress=True)
    assert "5/5" in capsys.readouterr().err
    run_benchmark(_tasks(3), tmp_path / "b", episode_fn=fe.fake_episode, progress=True)
    err = capsys.readouterr().err
    assert "5/12" in err and "12/12" in err  # resumed: the bar starts at the rows already done


def test_ray_missing_gives_install_hint(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(store.BenchmarkError, match=r"pip install 'avlib\[ray\]'"):
        run_benchmark(_tasks(2), tmp_path, episode_fn=fe.fake_episode, executor="ray", progress=False)


class _FakeRay(types.ModuleType):
    """Just enough of ray's API, run eagerly in this process, to exercise the ray executor's control flow."""

    class Ref:
        def __init__(self, fn, args):
            try:
                self.value, self.exc = fn(*args), None
            except Exception as e:  # noqa: BLE001
                self.value, self.exc = None, e

    def __init__(self):
        super().__init__("ray")
        self.inits = []

    def is_initialized(self):
        return bool(self.inits)

    def init(self, **kw):
        self.inits.append(kw)

    def remote(self, **opts):
        return lambda fn: types.SimpleNamespace(remote=lambda *a: _FakeRay.Ref(fn, a))

    def wait(self, refs, num_returns=1, timeout=None):
        return refs[:num_returns], refs[num_returns:]

    def get(self, ref):
        if ref.exc:
            raise ref.exc
        return ref.value


def test_ray_executor_control_flow_with_a_fake_ray(tmp_path, monkeypatch):
    fake = _FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setattr(executors, "_WORKER", {})
    monkeypatch.setattr(executors, "_worker_init", lambda fb, cb: executors._WORKER.update(fn=pickle.loads(fb),
                                                                             config=pickle.loads(cb), key=(fb, cb)))
    tasks = _tasks(3)
    a = run_benchmark(tasks, tmp_path / "s", episode_fn=fe.flaky_episode, progress=False)
    b = run_benchmark(tasks, tmp_path / "r", episode_fn=fe.flaky_episode, executor="ray", workers=2, progress=False)
    pd.testing.assert_frame_equal(a.drop(columns="traceback"), b.drop(columns="traceback"))
    assert fake.inits[0]["num_cpus"] == 2 and fake.inits[0]["runtime_env"]["env_vars"]["OMP_NUM_THREADS"] == "1"


def test_a_ray_that_cannot_start_is_a_clear_error_and_no_row(tmp_path, monkeypatch):
    """ray.init's startup timeout (a bare Exception, seen on an overloaded machine) becomes one BenchmarkError
    that says what to do; no row is written."""
    fake = _FakeRay()

    def init(**kw):
        raise Exception("The current node timed out during startup.")

    fake.init = init
    monkeypatch.setitem(sys.modules, "ray", fake)
    with pytest.raises(store.BenchmarkError, match="ray could not start a local node .*use executor 'process'"):
        run_benchmark(_tasks(1), tmp_path, episode_fn=fe.fake_episode, executor="ray", workers=2, progress=False)
    assert len(load_results(tmp_path)) == 0


def _or_skip_when_ray_cannot_start(run):
    """run(); skipped (with ray's reason) when ray's local node does not start: its 30 s startup timeout is
    hard-coded in ray 2.60 and is met on an overloaded machine, which says nothing about avlib's rows."""
    try:
        return run()
    except store.BenchmarkError as exc:
        if "ray could not start a local node" in str(exc):
            pytest.skip(f"ray did not start on this machine: {exc}")
        raise


def test_ray_executor_matches_serial(tmp_path):
    """A real local Ray instance runs an episode function defined in the tests folder (its import path and
    AVLIB_* variables reach the workers) and gives the serial executor's rows."""
    ray = pytest.importorskip("ray")
    tasks = _tasks(2)
    a = run_benchmark(tasks, tmp_path / "s", episode_fn=fe.fake_episode, progress=False)
    try:
        b = _or_skip_when_ray_cannot_start(lambda: run_benchmark(tasks, tmp_path / "r", episode_fn=fe.fake_episode,
                                                                 executor="ray", workers=2, progress=False))
    finally:
        ray.shutdown()
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.slow
def test_a_real_local_ray_gives_the_rows_of_the_process_executor(tmp_path):
    """A small real study (simulator, perception, grasp synthesis, two policies) on a real local Ray instance
    (2 CPUs, 127.0.0.1): the same rows as the process executor, timings aside."""
    ray = pytest.importorskip("ray")
    tasks = make_tasks("prism_10x8x4", 2, "random,heuristic3d", seed=0)
    proc = tmp_path / "process"
    run_benchmark(tasks, proc, executor="process", workers=2, progress=False)
    try:
        _or_skip_when_ray_cannot_start(lambda: run_benchmark(tasks, tmp_path / "ray", executor="ray", workers=2,
                                                             progress=False))
    finally:
        ray.shutdown()
    rows = load_results(tmp_path / "ray")
    assert len(rows) == len(tasks) and (rows["error"] == "").all()
    assert store.compare_results(proc, tmp_path / "ray").empty


def test_task_is_hashable_and_keyed():
    t = Task("prism_6x6x6", 0, 3, 45.0, "random", 7)
    assert t.key == "prism_6x6x6|3|random" and {t: 1}[t] == 1 and t.fields()["seed"] == 7


def test_a_result_folder_of_the_unlayered_version_is_still_accepted(tmp_path):
    """Folders written before the layering name the episode function avlib.episode:run_task; the same grid run
    again into such a folder finds every row stored (nothing re-run, nothing refused)."""
    import json

    tasks = make_tasks(["prism_10x8x4"], 1, ["random"], seed=0)
    dst = tmp_path / "old"
    before = run_benchmark(tasks, dst, progress=False)
    man = store.read_manifest(dst)
    assert store.LEGACY_EPISODE_FNS["avlib.episode:run_task"] == man["episode_fn"]
    man["episode_fn"] = "avlib.episode:run_task"
    (dst / "manifest.json").write_text(json.dumps(man))
    after = run_benchmark(tasks, dst, progress=False)
    assert len(after) == len(before) == len(tasks)
    assert store.read_manifest(dst)["runs"][-1]["new_rows"] == 0


def test_compare_results_finds_exactly_the_changed_cells(tmp_path):
    """Two runs of the same grid agree cell for cell (timings aside); a changed value and a missing row show up,
    and nothing else does."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tasks = _tasks(2)
    a, b = tmp_path / "a", tmp_path / "b"
    run_benchmark(tasks, a, episode_fn=fe.fake_episode, progress=False)
    run_benchmark(tasks, b, episode_fn=fe.fake_episode, progress=False)
    assert store.compare_results(a, b).empty
    (part,) = b.glob("part-*.parquet")  # a complete run is compacted into one part
    raw = pq.read_table(part)
    df = raw.to_pandas()
    changed_key, dropped_key = df["key"].iloc[0], df["key"].iloc[1]
    df.loc[df["key"] == changed_key, "steps"] = 99
    df = df[df["key"] != dropped_key]
    part.unlink()
    pq.write_table(pa.Table.from_pandas(df, schema=raw.schema, preserve_index=False), b / "part-edited.parquet")
    diff = store.compare_results(a, b)
    assert sorted(map(tuple, diff[["key", "column"]].to_numpy().tolist())) == sorted(
        [(changed_key, "steps"), (dropped_key, "<row>")])
    assert diff.loc[diff["column"] == "steps", "b"].tolist() == [99]


def test_derive_seed_is_seedsequence_over_crc32_of_names():
    """Names enter as their CRC-32 (so the value is the same on every machine and Python); 63 bits fit in int64,
    32 bits are the SeedSequence's first uint32 word (the DQN's per-episode reset seed of avlib 0.1.0)."""
    import zlib

    import numpy as np

    from avlib.study.tasks import derive_seed

    ss = np.random.SeedSequence([3, zlib.crc32(b"prism_6x6x6"), 7, zlib.crc32(b"random")])
    assert derive_seed(3, "prism_6x6x6", 7, "random") == int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))
    assert derive_seed(3, "prism_6x6x6", 7, "random") == episode_seed(3, "prism_6x6x6", 7, "random")
    assert derive_seed(5, 11, bits=32) == int(np.random.SeedSequence([5, 11]).generate_state(1)[0])
    assert derive_seed(3, "a") != derive_seed(3, "b") and 0 <= derive_seed(1, 2) < 2 ** 63
    with pytest.raises(ValueError, match="bits"):
        derive_seed(1, bits=16)


def test_release_memory_trims_only_above_its_limit():
    """Below the limit nothing is done (no re-faulting of freed memory); above it glibc's trim runs."""
    import sys

    from avlib.study.executors import _rss_mb, release_memory

    assert _rss_mb() > 10
    assert release_memory(above_mb=1e9) is False
    if sys.platform.startswith("linux"):
        assert release_memory(above_mb=0) is True
