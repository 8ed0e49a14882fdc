"""A setup error never becomes a result; recorded episode errors are retried; the manifest pins the meshes; the
progress summary and the report say what is missing (issue 13 items 1, 4, 6)."""
from __future__ import annotations

import json
import os
import shutil

import _fake_episode as fe
import pytest

from avlib.config import paper
from avlib.sim.objects import ObjectError
from avlib.study import store
from avlib.study.runner import progress_summary, run_benchmark
from avlib.study.store import IncompatibleResultsError, SetupError, load_results
from avlib.study.tasks import make_tasks

BROKEN = {"object": None}  # the object whose "mesh" is broken in broken_episode
FLAKY = {"on": True}


def broken_episode(task, config) -> dict:
    if task.object == BROKEN["object"]:
        raise ObjectError(f"mesh file /x/{task.object}.obj holds no triangles")
    return fe.fake_episode(task, config)


def flaky_episode(task, config) -> dict:
    if FLAKY["on"] and task.pose_number % 2 == 0:
        raise RuntimeError(f"transient failure on {task.key}")
    return fe.fake_episode(task, config)


def _tasks(n=4, policies="random,brick"):
    return make_tasks("prism_6x6x6,prism_20x6x5", n, policies)


def test_a_setup_error_stops_the_run_and_leaves_no_row(tmp_path):
    tasks = _tasks()
    BROKEN["object"] = "prism_20x6x5"
    try:
        with pytest.raises(SetupError, match=r"prism_20x6x5\|0\|random.*holds no triangles.*8 of 16 episodes saved"):
            run_benchmark(tasks, tmp_path, episode_fn=broken_episode, progress=False, schedule="given")
    finally:
        BROKEN["object"] = None
    df = load_results(tmp_path)
    assert set(df.object) == {"prism_6x6x6"} and len(df) == 8 and (df.error == "").all()
    man = store.read_manifest(tmp_path)
    assert man["runs"][-1]["status"] == "setup error" and "holds no triangles" in man["runs"][-1]["setup_error"]
    df = run_benchmark(tasks, tmp_path, episode_fn=broken_episode, progress=False)  # fixed: the rest runs
    assert len(df) == 16 and (df.error == "").all()


def test_a_broken_mesh_under_the_real_episode_function_leaves_no_row(tmp_path, monkeypatch):
    root = tmp_path / "ycb"
    (root / "025_mug" / "google_16k").mkdir(parents=True)
    (root / "025_mug" / "google_16k" / "textured.obj").write_text("")
    monkeypatch.setenv("AVLIB_YCB_ROOT", str(root))
    tasks = make_tasks("025_mug", 1, "random")
    with pytest.raises(SetupError, match="025_mug.*holds no triangles"):
        run_benchmark(tasks, tmp_path / "out", progress=False)
    assert len(load_results(tmp_path / "out")) == 0


def test_an_unknown_policy_under_the_real_episode_function_is_a_setup_error(tmp_path):
    tasks = make_tasks("prism_6x6x6", 1, "no_such_policy")
    with pytest.raises(SetupError, match="unknown policy 'no_such_policy'"):
        run_benchmark(tasks, tmp_path, progress=False)
    assert len(load_results(tmp_path)) == 0


def test_recorded_errors_are_retried_only_when_asked(tmp_path):
    tasks = _tasks()
    FLAKY["on"] = True
    first = run_benchmark(tasks, tmp_path, episode_fn=flaky_episode, progress=False)
    bad = set(first.key[first.error != ""])
    assert len(bad) == 8 and all(k.split("|")[1] in ("0", "2") for k in bad)
    FLAKY["on"] = False
    kept = run_benchmark(tasks, tmp_path, episode_fn=flaky_episode, progress=False, retry_errors=False)
    assert set(kept.key[kept.error != ""]) == bad  # keep: nothing re-ran
    again = run_benchmark(tasks, tmp_path, episode_fn=flaky_episode, progress=False, retry_errors=True)
    assert len(again) == 16 and again.key.is_unique and (again.error == "").all()
    good = first[first.error == ""].reset_index(drop=True)
    assert again[again.key.isin(good.key)].reset_index(drop=True)[["key", "steps", "path"]].equals(
        good[["key", "steps", "path"]])
    for k in bad:  # the retried rows are the episode's own rows now
        t = next(t for t in tasks if t.key == k)
        assert again.set_index("key").at[k, "steps"] == fe.fake_episode(t, paper())["steps"]
    assert store.read_manifest(tmp_path)["runs"][-1]["retried_errors"] == 8


def test_the_manifest_records_the_ycb_root_and_refuses_another_mesh(tmp_path, ycb_root, monkeypatch):
    root = tmp_path / "ycb"
    (root / "025_mug").mkdir(parents=True)
    shutil.copytree(ycb_root / "025_mug" / "google_16k", root / "025_mug" / "google_16k")
    monkeypatch.setenv("AVLIB_YCB_ROOT", str(root))
    tasks = make_tasks("025_mug", 2, "random")
    run_benchmark(tasks, tmp_path / "out", episode_fn=fe.fake_episode, progress=False)
    man = store.read_manifest(tmp_path / "out")
    assert man["ycb_root"] == str(root.resolve())
    import hashlib

    mesh = root / "025_mug" / "google_16k" / "textured.obj"
    assert man["meshes"]["025_mug"]["path"] == str(mesh)
    assert man["meshes"]["025_mug"]["sha256"] == hashlib.sha256(b"textured.obj\0" + mesh.read_bytes()).hexdigest()
    lines = mesh.read_text().splitlines(keepends=True)
    faces = [i for i, ln in enumerate(lines) if ln.startswith("f ")]
    mesh.write_text("".join(ln for i, ln in enumerate(lines) if i not in set(faces[int(0.88 * len(faces)):])))
    more = make_tasks("025_mug", 2, "random,brick")
    with pytest.raises(IncompatibleResultsError, match="mesh of 025_mug differs"):
        run_benchmark(more, tmp_path / "out", episode_fn=fe.fake_episode, progress=False)
    df = run_benchmark(more, tmp_path / "out", episode_fn=fe.fake_episode, progress=False, force=True)
    assert len(df) == 4 and store.read_manifest(tmp_path / "out")["runs"][-1]["forced"]


def test_progress_summary_counts_only_the_grid_and_never_goes_negative(tmp_path):
    run_benchmark(_tasks(4), tmp_path, episode_fn=fe.fake_episode, progress=False)
    df = load_results(tmp_path)
    s = progress_summary(df, _tasks(2))  # a smaller grid than what is stored
    assert (s["remaining"] == 0).all() and (s["done"] == s["total"]).all() and s["total"].sum() == 8


def test_report_says_an_incomplete_run_is_incomplete_and_writes_tables_elsewhere(tmp_path, capsys):
    from avlib.metrics.report import write_report

    tasks = _tasks(4, "random,bfs")
    d = tmp_path / "res"
    with pytest.raises(SetupError):  # a run that stops part way: 8 of the 16 episodes stored
        BROKEN["object"] = "prism_20x6x5"
        try:
            run_benchmark(tasks, d, episode_fn=broken_episode, progress=False, schedule="given")
        finally:
            BROKEN["object"] = None
    before = sorted(os.listdir(d))
    write_report(d, tmp_path / "figs", tables_dir=tmp_path / "tables")
    out = capsys.readouterr().out
    assert "incomplete (setup error): 8 of 16 episodes stored, 8 missing" in out
    assert sorted(os.listdir(d)) == before  # nothing written into the results folder
    assert (tmp_path / "tables" / "success_curves.csv").is_file()
    assert (tmp_path / "tables" / "comparison.md").is_file() and (tmp_path / "figs" / "fig10.png").is_file()
    run_benchmark(tasks, d, episode_fn=broken_episode, progress=False)  # finished
    write_report(d, tmp_path / "figs", tables_dir=tmp_path / "tables")
    assert "episodes stored" not in capsys.readouterr().out


def test_report_of_a_manifest_without_run_lists_uses_the_grid(tmp_path, capsys):
    from avlib.metrics.report import missing_episodes

    run_benchmark(_tasks(2), tmp_path, episode_fn=fe.fake_episode, progress=False)
    man = json.loads((tmp_path / "manifest.json").read_text())
    for r in man["runs"]:
        r.pop("objects"), r.pop("policies")
    man["grid"]["n_poses"] = 3
    (tmp_path / "manifest.json").write_text(json.dumps(man))
    assert missing_episodes(tmp_path, load_results(tmp_path)) == (8, 12, "complete")


def test_report_says_a_run_that_holds_the_lock_is_still_running(tmp_path):
    from avlib.metrics.report import missing_episodes

    tasks = _tasks(2)
    run_benchmark(tasks[:5], tmp_path, episode_fn=fe.fake_episode, progress=False)
    df = load_results(tmp_path)
    assert missing_episodes(tmp_path, df) is None  # the run asked for 5 rows and has them
    man = store.read_manifest(tmp_path)
    man["runs"][-1].update(status="running", n_tasks=8)  # as if it were a run of the whole 2 x 2 x 2 grid
    (tmp_path / "manifest.json").write_text(json.dumps(man))
    assert missing_episodes(tmp_path, df) == (5, 8, "running")
    with store._locked(tmp_path):
        assert missing_episodes(tmp_path, df) == (5, 8, "still running")


def test_code_commit_is_head_and_dirty_only_for_uncommitted_code():
    """store.code_commit: the checkout's HEAD (short hash), with -dirty exactly when avlib/ or pyproject.toml has
    uncommitted changes (results written into the tree do not count)."""
    import subprocess
    from pathlib import Path

    from avlib.study.store import code_commit

    root = Path(__file__).resolve().parents[1]
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "avlib", "pyproject.toml"],
                           cwd=root, capture_output=True, text=True).stdout.strip() != ""
    got = code_commit()
    assert head.stdout.strip().startswith(got.removesuffix("-dirty")) and len(got.removesuffix("-dirty")) >= 7
    assert got.endswith("-dirty") == dirty


def test_ctrl_c_just_as_a_chunk_lands_never_stores_its_rows_twice(tmp_path, monkeypatch):
    """Ctrl-C arrives right after a chunk file of rows landed, before the buffer let go of them: the chunk and the
    emptied buffer go together, so the flush on the way out writes nothing again and every row is stored once."""
    import signal
    import warnings

    import pyarrow.parquet as pq

    import avlib.study.executors as ex

    real = ex._write_table

    def write_then_ctrl_c(out_dir, table):
        path = real(out_dir, table)
        os.kill(os.getpid(), signal.SIGINT)  # the signal lands now, as the chunk is on disk
        return path

    monkeypatch.setattr(ex, "_write_table", write_then_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(_tasks(), tmp_path, episode_fn=fe.fake_episode, progress=False, chunk_size=3)
    monkeypatch.setattr(ex, "_write_table", real)
    keys = [k for p in sorted(tmp_path.glob("part-*.parquet")) for k in pq.read_table(p, columns=["key"])["key"]]
    assert len(keys) == 3 and len(set(keys)) == 3  # one chunk, each row once
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # load_results warns when it drops duplicate rows
        again = run_benchmark(_tasks(), tmp_path, episode_fn=fe.fake_episode, progress=False)
    assert len(again) == 16 and again.key.is_unique
