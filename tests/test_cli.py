"""The command-line contract (docs/method.md M9.1): `objects`, `capture`, `assets fetch-ycb`, `demo`."""
import io
import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

from avlib.cli import main

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    e = dict(os.environ)
    if env is not None:
        e.update(env)
        for k, v in list(e.items()):
            if v is None:
                del e[k]
    return subprocess.run([sys.executable, "-m", "avlib", *args], capture_output=True, text=True, env=e,
                          cwd=ROOT, timeout=300)


def test_objects_lists_ycb_then_procedural(ycb_root):
    r = run_cli("objects", env={"AVLIB_YCB_ROOT": str(ycb_root)})
    assert r.returncode == 0, r.stderr
    ids = r.stdout.split()
    assert ids[0] == "003_cracker_box" and "072-a_toy_airplane" in ids
    assert ids.index("057_racquetball") < ids.index("prism_6x6x6")
    assert ids[-1] == "lego_l_assembly"


def test_objects_without_ycb_root(monkeypatch, capsys):
    monkeypatch.delenv("AVLIB_YCB_ROOT", raising=False)
    monkeypatch.setenv("AVLIB_ASSETS", str(ROOT / "assets"))
    assert main(["objects"]) == 0
    out = capsys.readouterr().out.split()
    assert out[0] == "prism_6x6x6" and not any(o[:3].isdigit() for o in out)


def test_capture_writes_the_contract_npz(tmp_path, capsys):
    out = tmp_path / "cap.npz"
    rrd = tmp_path / "cap.rrd"
    assert main(["capture", "--object", "prism_10x8x4", "--yaw", "15", "--views", "180,25.714;206.11,33.34;0,45",
                 "--out", str(out), "--rrd", str(rrd)]) == 0
    msg = json.loads(capsys.readouterr().out)
    d = np.load(out)
    for key in ("object_points", "unexplored_points", "table_height", "object_pose", "mesh_path", "camera_poses",
                "K", "view_times_s"):
        assert key in d.files
    assert d["object_points"].shape[1] == 3 and len(d["object_points"]) == msg["object_points"] > 100
    assert d["unexplored_points"].shape[1] == 3 and len(d["unexplored_points"]) > 1000
    assert d["camera_poses"].shape == (3, 4, 4) and d["view_times_s"].shape == (3,)
    assert np.all(d["view_times_s"] > 0)
    assert float(d["table_height"]) == pytest.approx(0.125, abs=0.001)
    assert np.allclose(d["K"], [[554.254691191187, 0, 320.5], [0, 554.254691191187, 240.5], [0, 0, 1]])
    assert str(d["mesh_path"]).endswith("mesh.obj")
    # camera z axis looks at the table-top centre from 0.40 m
    T = d["camera_poses"][0]
    to_c = np.array([0.45, 0, 0.125]) - T[:3, 3]
    assert np.linalg.norm(to_c) == pytest.approx(0.40) and np.allclose(T[:3, 2], to_c / 0.40)
    # the object points lie on the object (inside its pose's bounding box, a few mm of slack)
    from avlib.sim.objects import get_object, load_mesh

    mesh = load_mesh(get_object("prism_10x8x4"))
    local = (d["object_points"] - d["object_pose"][:3, 3]) @ d["object_pose"][:3, :3]
    assert np.all(np.abs(local) <= mesh.extents / 2 + 0.004)
    from avlib.viz import rrd_summary

    summary = rrd_summary(rrd)
    assert summary["num_steps"] == 3
    counts = summary["point_counts"]["world/object"]
    assert counts[-1] == len(d["object_points"])


@pytest.mark.parametrize("args,needle", [
    (["capture", "--object", "bogus", "--views", "180,45", "--out", "x.npz"], "unknown object 'bogus'"),
    (["capture", "--object", "prism_6x6x6", "--views", "180,95", "--out", "x.npz"], "polar angle must be <= 85"),
    (["capture", "--object", "prism_6x6x6", "--views", "180", "--out", "x.npz"], "AZIMUTH,POLAR"),
])
def test_bad_input_gives_clear_error_and_exit_2(args, needle, tmp_path):
    r = run_cli(*args)
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr


def test_ycb_object_without_root_is_a_clear_error(tmp_path):
    r = run_cli("capture", "--object", "025_mug", "--views", "180,45", "--out", str(tmp_path / "x.npz"),
                env={"AVLIB_YCB_ROOT": None, "AVLIB_ASSETS": str(tmp_path)})
    assert r.returncode == 2 and "AVLIB_YCB_ROOT" in r.stderr and "Traceback" not in r.stderr


def test_fetch_ycb_from_a_local_mirror(tmp_path, monkeypatch, capsys):
    """The downloader against a file:// mirror holding one archive in the official layout."""
    mirror = tmp_path / "mirror" / "google"
    mirror.mkdir(parents=True)
    obj = b"v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    with tarfile.open(mirror / "999_test_google_16k.tgz", "w:gz") as tar:
        info = tarfile.TarInfo("999_test/google_16k/textured.obj")
        info.size = len(obj)
        tar.addfile(info, io.BytesIO(obj))
    root = tmp_path / "ycb"
    assert main(["assets", "fetch-ycb", "--objects", "999_test", "--root", str(root),
                 "--base-url", (tmp_path / "mirror").as_uri() + "/"]) == 0
    assert (root / "999_test" / "google_16k" / "textured.obj").read_bytes() == obj
    assert "1 object(s)" in capsys.readouterr().out
    # offline (nothing at the URL): a clear error naming the URL and the manual route, exit 2
    assert main(["assets", "fetch-ycb", "--objects", "998_missing", "--root", str(root),
                 "--base-url", (tmp_path / "mirror").as_uri() + "/"]) == 2
    err = capsys.readouterr().err
    assert "998_missing_google_16k.tgz" in err and "AVLIB_YCB_ROOT" in err
    from avlib.sim.objects import get_object

    assert get_object("999_test", root).source == "ycb"


def test_demo_runs_on_procedural_object(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("AVLIB_YCB_ROOT", raising=False)
    monkeypatch.setenv("AVLIB_ASSETS", str(ROOT / "assets"))
    assert main(["demo", "--out", str(tmp_path), "--poses", "1", "--workers", "1",
                 "--figures", str(tmp_path / "figs")]) == 0
    out = capsys.readouterr().out
    assert "prism_10x8x4" in out and "median view time" in out
    assert (tmp_path / "demo_prism_10x8x4.npz").is_file() and (tmp_path / "demo_prism_10x8x4.rrd").is_file()
    # the study across all nine policies on procedural objects, then the report
    from avlib.study.store import load_results

    df = load_results(tmp_path / "demo_study")
    assert len(df) == 3 * 9 and set(df.policy) == {"random", "brick", "bfs", "heuristic2d", "heuristic3d",
                                                    "infogain", "pca_lda", "pca_lr", "dqn"}
    assert (tmp_path / "figs" / "fig10.png").stat().st_size > 10000
    assert (tmp_path / "demo_study" / "success_curves.csv").is_file()


def test_report_command_is_wired(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing"), "--figures", str(tmp_path / "f")]) == 2
    assert "error" in capsys.readouterr().err.lower()


def test_grasp_json_names_the_funnel_stage(capsys):
    from avlib.grasp.synthesis import FUNNEL_STAGES

    # all around: a grasp; the start view alone of a 20 cm long prism: whatever happens, the stage says why
    for views in ("180,25.714;0,45;90,45;180,45;270,45;0,0", "180,25.714"):
        assert main(["grasp", "--object", "prism_10x8x4", "--yaw", "20", "--views", views, "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        f = out["funnel"]
        assert f["stage"] in FUNNEL_STAGES + ("chosen",)
        assert (out["grasp"] is not None) == (f["stage"] == "chosen")
        assert f["n_points"] >= f["n_curvature_height_ok"] >= f["n_usable"]
        if out["grasp"] is not None:
            assert 0 <= out["grasp"]["rank"] < f["n_candidates"]
