"""Every mistake a user can make on the command line is one `error: <what> (<what to do>)` line on stderr and exit
code 2, never a traceback (issue 13; docs/method.md M9.1). Each case is a row: arguments, expected exit code, a
phrase the output must contain. Run as subprocesses, so that what is printed is exactly what a user sees."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LONG = "x" * 300
P = ["--object", "prism_6x6x6"]  # a small procedural object: no YCB root needed


def run_cli(*args: str, env: dict | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    e = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, "-m", "avlib", *args], capture_output=True, text=True, env=e, cwd=cwd,
                          timeout=300)


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("cli_errors")
    (d / "a_file").write_text("not a folder\n")
    (d / "a_dir").mkdir()
    bad = d / "bad_ycb" / "025_mug" / "google_16k"
    bad.mkdir(parents=True)
    (bad / "textured.obj").write_text("")  # an empty mesh
    return d


# (arguments with {w} = the work folder, exit code, phrase of stderr, or of stdout for exit code 0)
CASES = [
    # output paths (issue 13 item 2)
    (["capture", *P, "--views", "180,45", "--out", "{w}/a_dir"], 2, "is a folder"),
    (["capture", *P, "--views", "180,45", "--out", "{w}/a_file/x.npz"], 2, "is a file, not a folder"),
    (["capture", *P, "--views", "180,45", "--out", "/sys/x.npz"], 2, "cannot write in /sys"),
    (["capture", *P, "--views", "180,45", "--out", "{w}/" + LONG + ".npz"], 2, "choose a shorter name"),
    (["capture", *P, "--views", "180,45", "--out", "{w}/x.npz", "--rrd", "/sys/x.rrd"], 2, "--rrd /sys/x.rrd"),
    (["episode", *P, "--policy", "random", "--rrd", "{w}/a_dir", "--json"], 2, "--rrd"),
    (["bench", "--objects", "prism_6x6x6", "--poses", "1", "--policies", "random", "--out", "{w}/a_file"], 2,
     "is a file, not a folder"),
    (["bench", "--objects", "prism_6x6x6", "--poses", "1", "--policies", "random", "--out", "{w}/a_file/sub"], 2,
     "is a file, not a folder"),
    (["bench", "--objects", "prism_6x6x6", "--poses", "1", "--policies", "random", "--out", "/sys/b"], 2,
     "cannot write in /sys"),
    (["train", "ssl", "--poses", "1", "--out", "{w}/a_file"], 2, "is a file, not a folder"),
    (["train", "dqn", "--episodes", "1", "--out", "{w}/a_file"], 2, "is a file, not a folder"),
    (["assets", "fetch-ycb", "--objects", "025_mug", "--root", "{w}/a_file"], 2, "is a file, not a folder"),
    # numbers out of range (items 2, 4)
    (["bench", "--objects", "prism_6x6x6", "--poses", "0", "--policies", "random", "--out", "{w}/b0"], 2,
     "--poses must be >= 1"),
    (["bench", "--objects", "prism_6x6x6", "--poses", "1", "--policies", "random", "--workers", "0",
      "--out", "{w}/b0"], 2, "--workers must be >= 1"),
    (["bench", "--objects", "prism_6x6x6", "--poses", "1", "--policies", "random", "--seed", "-1",
      "--out", "{w}/b0"], 2, "--seed must be >= 0"),
    (["train", "ssl", "--poses", "-1", "--out", "{w}/ssl"], 2, "--poses must be >= 1"),
    (["train", "ssl", "--poses", "1", "--workers", "0", "--out", "{w}/ssl"], 2, "--workers must be >= 1"),
    (["train", "ssl", "--poses", "1", "--objects", "nope", "--out", "{w}/ssl"], 2, "unknown object 'nope'"),
    (["train", "dqn", "--start", "10,95", "--episodes", "1", "--out", "{w}/dqn"], 2, "polar angle must be <= 85"),
    (["train", "dqn", "--start", "10", "--episodes", "1", "--out", "{w}/dqn"], 2, "--start must be AZ,POLAR"),
    (["train", "dqn", "--double", "--episodes", "1", "--out", "{w}/dqn"], 2, "--double needs a target network"),
    # names
    (["bench", "--objects", "nope", "--poses", "1", "--policies", "random", "--out", "{w}/b0"], 2,
     "unknown object 'nope'"),
    (["bench", "--objects", "prism_6x6x6", "--poses", "1", "--policies", "nope", "--out", "{w}/b0"], 2,
     "unknown policy 'nope'"),
    (["episode", *P, "--policy", "nope", "--json"], 2, "unknown policy 'nope'"),
    (["capture", "--object", "bogus", "--views", "180,45", "--out", "{w}/x.npz"], 2, "unknown object 'bogus'"),
    # a broken mesh is a setup error: stopped before any episode runs (item 1)
    (["bench", "--objects", "025_mug", "--poses", "1", "--policies", "random", "--out", "{w}/b_bad",
      "AVLIB_YCB_ROOT={w}/bad_ycb"], 2, "holds no triangles"),
    # views (item 7): a negative azimuth is a value, not an option
    (["capture", *P, "--views", "-10,95", "--out", "{w}/x.npz"], 2, "polar angle must be <= 85"),
    (["grasp", *P, "--views", "-10,95", "--json"], 2, "polar angle must be <= 85"),
    (["capture", *P, "--views", "180", "--out", "{w}/x.npz"], 2, "AZIMUTH,POLAR"),
    # report (items 4, 6)
    (["report", "{w}/missing"], 2, "does not exist"),
    (["report", "{w}/a_file"], 2, "is not a folder"),
    # help (item 7)
    (["train", "--help"], 0, "train ssl"),
    (["train"], 2, "{ssl,dqn}"),
    (["episode", "--help"], 0, "Policies: random, brick, bfs"),
    (["capture", "--help"], 0, "prism_6x6x6"),
    (["bench", "--help"], 0, "--keep-errors"),
    (["report", "--help"], 0, "--tables"),
]


def _ids(case) -> str:
    return " ".join(a if len(a) < 30 else a[:12] + "..." for a in case[0])


@pytest.mark.parametrize("args,code,phrase", CASES, ids=[_ids(c) for c in CASES])
def test_each_mistake_is_one_line_and_exit_code(args, code, phrase, work):
    env = {}
    argv = []
    for a in args:
        a = a.replace("{w}", str(work))
        if a.startswith("AVLIB_") and "=" in a:
            k, v = a.split("=", 1)
            env[k] = v
        else:
            argv.append(a)
    r = run_cli(*argv, env=env)
    assert r.returncode == code, (r.stdout[-500:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    assert "build time" not in r.stderr  # pybullet's banner is silenced
    assert phrase in (r.stdout if code == 0 else r.stderr), r.stderr
    if code == 2 and not argv[-1] == "--help" and "usage:" not in r.stderr:
        errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error: ")]
        assert len(errors) == 1, r.stderr  # one line, and it is the last thing said
        assert r.stderr.rstrip().endswith(errors[0])
    if "b_bad" in " ".join(argv):
        assert not list((work / "b_bad").glob("part-*.parquet"))  # no row of a setup error


def test_workers_above_the_cores_are_capped_with_a_note(work):
    r = run_cli("bench", "--objects", "prism_6x6x6", "--poses", "1", "--policies", "brick", "--workers", "1000",
                "--executor", "serial", "--out", str(work / "b_cap"))
    assert r.returncode == 0, r.stderr
    assert f"--workers 1000 capped at {os.cpu_count()}" in r.stderr and "build time" not in r.stderr
    import json

    man = json.loads((work / "b_cap" / "manifest.json").read_text())
    assert man["runs"][-1]["workers"] == os.cpu_count()


_SLOW_BENCH = """
import sys, tests._fake_episode as fe, avlib.study.dispatch as d
d.episode_fn_for = lambda preset: fe.slow_episode   # `bench`'s episode function, slowed, no simulator
from avlib.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize(("workers", "sig", "code"), [("1", signal.SIGINT, 130), ("2", signal.SIGINT, 130),
                                                       ("2", signal.SIGTERM, 143)])  # serial; spawned workers
def test_ctrl_c_during_bench_saves_rows_and_says_how_many(tmp_path, workers, sig, code):
    """Ctrl-C, or SIGTERM (`kill PID`, which reaches a background job that ignores Ctrl-C), stops a bench run
    cleanly: the rows so far are saved and the run is recorded as interrupted."""
    out = tmp_path / "b"
    args = ["bench", "--objects", "prism_6x6x6", "--poses", "8", "--policies", "random,brick", "--workers", workers,
            "--out", str(out)]
    # a shell runs background jobs with SIGINT ignored, and Python then never raises KeyboardInterrupt: give the
    # child the default disposition, as a terminal would
    p = subprocess.Popen([sys.executable, "-c", _SLOW_BENCH, *args], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "AVLIB_FAKE_SLEEP": "1.0"},
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob("part-*.parquet")):
        time.sleep(0.1)  # the first rows are saved (every 5 s or 8 rows); 1 s per episode leaves ~10 s to stop it
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    assert "Traceback" not in err
    import warnings

    from avlib.study.store import load_results

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no row stored twice (load_results warns when it drops duplicates)
        n = len(load_results(out))
    assert 0 < n < 16, err
    assert f"interrupted: {n} of 16 episodes saved, rerun the same command to resume" in err
    from avlib.study.store import read_manifest

    man = read_manifest(out)
    assert man["runs"][-1]["status"] == "interrupted"
    assert man["episode_fn"] == "tests._fake_episode:slow_episode"  # the slowed episodes ran, not the simulator's


def test_the_episode_record_is_printed_even_when_the_recording_cannot_be_written(tmp_path, capsys, monkeypatch):
    import errno
    import json

    import avlib.episode.engine as engine
    from avlib.cli import main

    def no_space(rec, path):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(engine, "save_episode_rrd", no_space)
    assert main(["episode", *P, "--policy", "brick", "--rrd", str(tmp_path / "e.rrd"), "--json"]) == 2
    out, err = capsys.readouterr()
    rec = json.loads(out)
    assert rec["object"] == "prism_6x6x6" and rec["policy"] == "brick" and isinstance(rec["success"], bool)
    assert err.strip() == (f"error: cannot use {tmp_path / 'e.rrd'}: No space left on device (free some disk space "
                           "and rerun the same command)")
