"""Tests for the rerun part of avlib.viz: write .rrd recordings and read them back."""
from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun")

from avlib.viz import RrdBox, RrdView, rrd_summary, subsample_evenly, write_views_rrd

K = np.array([[554.254691191187, 0.0, 320.5], [0.0, 554.254691191187, 240.5], [0.0, 0.0, 1.0]])
W, H = 640, 480


def look_at_pose(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-from-camera (RDF) pose of a camera at ``eye`` looking at ``target`` (world z up)."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def make_views(
    n: int = 3, *, seed: int = 0, n_obj: tuple[int, ...] = (100, 250, 400), n_unx: tuple[int, ...] = (3000, 2000, 1500),
    width: int = W, height: int = H,
) -> list[RrdView]:
    rng = np.random.default_rng(seed)
    target = np.array([0.0, 0.0, 0.05])
    views = []
    for i in range(n):
        az = 2 * np.pi * i / n
        eye = np.array([0.5 * np.cos(az), 0.5 * np.sin(az), 0.4])
        depth = rng.uniform(0.3, 1.2, (height, width))
        depth[rng.random(depth.shape) < 0.25] = np.nan
        views.append(
            RrdView(
                label=f"view {i} (az {np.degrees(az):.1f}, polar 25.7)",
                camera_pose=look_at_pose(eye, target),
                K=K,
                width=width,
                height=height,
                depth=depth,
                object_points=rng.normal(0.0, 0.03, (n_obj[i], 3)),
                unexplored_points=rng.uniform(-0.1, 0.1, (n_unx[i], 3)),
            )
        )
    return views


def read_rows(path: Path, entity: str, component: str) -> dict[int, np.ndarray]:
    """{view step: flattened numpy values of ``component`` at that step} for one entity, read with rerun."""
    from rerun.chunk import RrdReader

    out: dict[int, np.ndarray] = {}
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path.lstrip("/") != entity:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        col = batch.column(component)
        steps = batch.column("view").to_pylist() if "view" in batch.schema.names else [None] * batch.num_rows
        for r, t in enumerate(steps):
            vals = col.slice(r, 1).flatten()
            while hasattr(vals, "flatten"):  # nested list / fixed-size-list -> leaf values
                vals = vals.flatten()
            out[-1 if t is None else t] = vals.to_numpy(zero_copy_only=False)
    return out


def test_import_is_light() -> None:
    code = "import sys, avlib.viz; assert 'rerun' not in sys.modules, 'rerun imported eagerly'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1])


def test_roundtrip_three_views(tmp_path: Path) -> None:
    views = make_views()
    table = np.random.default_rng(5).uniform(-0.3, 0.3, (500, 3)) * [1, 1, 0]
    path = write_views_rrd(tmp_path / "sub" / "dir" / "ep.rrd", views, application_id="avlib_test", table_points=table)
    assert path == tmp_path / "sub" / "dir" / "ep.rrd" and path.is_file()

    from rerun_bindings import check_for_rrd_footer

    assert check_for_rrd_footer(path), "file not finalised on return"

    s = rrd_summary(path)
    assert s["application_id"] == "avlib_test"
    expected = {
        "log", "world", "world/table", "world/camera", "world/camera/image", "world/camera/image/depth",
        "world/object", "world/unexplored", "world/camera_path",
    }
    assert set(s["entities"]) == expected
    assert s["static_entities"] == ["world", "world/table"]
    assert s["steps"] == [0, 1, 2] and s["num_steps"] == 3
    assert s["point_counts"]["world/object"] == [100, 250, 400]
    assert s["point_counts"]["world/unexplored"] == [3000, 2000, 1500]
    assert s["camera_path_lengths"] == [1, 2, 3]
    assert s["log_texts"] == [[v.label] for v in views]  # no subsampling message below the limit

    # Depth: NaN -> 0, finite values unchanged (float32), shape via the image format.
    depth = read_rows(path, "world/camera/image/depth", "DepthImage:buffer")
    assert sorted(depth) == [0, 1, 2]
    for i, v in enumerate(views):
        got = np.frombuffer(depth[i].astype(np.uint8).tobytes(), dtype=np.float32).reshape(H, W)
        nan = np.isnan(v.depth)
        assert nan.any() and np.all(got[nan] == 0.0)
        np.testing.assert_array_equal(got[~nan], v.depth[~nan].astype(np.float32))
    meter = read_rows(path, "world/camera/image/depth", "DepthImage:meter")
    assert all(m.tolist() == [1.0] for m in meter.values())

    # Camera transform = world-from-camera; rerun stores mat3x3 column-major.
    trans = read_rows(path, "world/camera", "Transform3D:translation")
    mats = read_rows(path, "world/camera", "Transform3D:mat3x3")
    rel = read_rows(path, "world/camera", "Transform3D:relation")
    for i, v in enumerate(views):
        np.testing.assert_allclose(trans[i], v.camera_pose[:3, 3], atol=1e-6)
        np.testing.assert_allclose(mats[i].reshape(3, 3).T, v.camera_pose[:3, :3], atol=1e-6)
        assert rel[i].tolist() == [1]  # TransformRelation.ParentFromChild
    # The camera looks at the target: optical axis (z column) points from the eye towards (0, 0, 0.05).
    z_axis = mats[0].reshape(3, 3).T[:, 2]
    to_target = np.array([0.0, 0.0, 0.05]) - trans[0]
    assert np.dot(z_axis, to_target / np.linalg.norm(to_target)) > 0.999

    # Pinhole: K (column-major) and resolution [W, H].
    kk = read_rows(path, "world/camera/image", "Pinhole:image_from_camera")
    res = read_rows(path, "world/camera/image", "Pinhole:resolution")
    np.testing.assert_allclose(kk[2].reshape(3, 3).T, K, rtol=1e-6)
    assert res[2].tolist() == [W, H]

    # Camera path at the last step = all camera positions, in order.
    strip = read_rows(path, "world/camera_path", "LineStrips3D:strips")[2].reshape(-1, 3)
    np.testing.assert_allclose(strip, [v.camera_pose[:3, 3] for v in views], atol=1e-6)

    # Object points are logged verbatim (float32), and the two point sets have different colours.
    obj = read_rows(path, "world/object", "Points3D:positions")
    np.testing.assert_allclose(obj[1].reshape(-1, 3), views[1].object_points, atol=1e-6)
    c_obj = read_rows(path, "world/object", "Points3D:colors")[0]
    c_unx = read_rows(path, "world/unexplored", "Points3D:colors")[0]
    assert c_obj.size == 1 and c_unx.size == 1 and c_obj[0] != c_unx[0]
    r_obj = read_rows(path, "world/object", "Points3D:radii")[0]
    r_unx = read_rows(path, "world/unexplored", "Points3D:radii")[0]
    assert r_unx[0] < r_obj[0]

    # World coordinates: static RIGHT_HAND_Z_UP on "world".
    import rerun as rr

    xyz = read_rows(path, "world", "ViewCoordinates:xyz")[-1]
    expected_xyz = np.asarray(rr.components.ViewCoordinatesBatch(rr.ViewCoordinates.RIGHT_HAND_Z_UP).as_arrow_array()
                              .flatten().to_numpy(zero_copy_only=False))
    np.testing.assert_array_equal(xyz, expected_xyz)


def test_subsampling_above_max_unexplored(tmp_path: Path) -> None:
    views = make_views(n_unx=(1000, 400, 1001), width=8, height=6)
    path = write_views_rrd(tmp_path / "s.rrd", views, max_unexplored=400)
    s = rrd_summary(path)
    assert s["point_counts"]["world/unexplored"] == [400, 400, 400]
    assert s["log_texts"][0] == [views[0].label, "world/unexplored: subsampled evenly from 1000 to 400 points"]
    assert s["log_texts"][1] == [views[1].label]  # exactly at the limit: untouched, no message
    assert len(s["log_texts"][2]) == 2 and "from 1001 to 400" in s["log_texts"][2][1]
    # The logged points are the evenly spaced rows of the input (every 2.5th row for 1000 -> 400).
    got = read_rows(path, "world/unexplored", "Points3D:positions")[0].reshape(-1, 3)
    idx = (np.arange(400) * 1000) // 400
    np.testing.assert_allclose(got, views[0].unexplored_points[idx], atol=1e-6)
    assert idx[1] - idx[0] in (2, 3) and idx[-1] == 997


def test_subsample_evenly() -> None:
    pts = np.arange(30).reshape(10, 3)
    assert subsample_evenly(pts, 10) is pts
    sub = subsample_evenly(pts, 4)
    np.testing.assert_array_equal(sub[:, 0] // 3, [0, 2, 5, 7])
    assert len(subsample_evenly(np.zeros((1_000_003, 3)), 200_000)) == 200_000


def test_boxes_logged_at_last_step(tmp_path: Path) -> None:
    views = make_views(width=8, height=6)
    pose = np.eye(4)
    pose[:3, 3] = [0.1, -0.2, 0.3]
    c, s_ = np.cos(0.3), np.sin(0.3)
    pose[:3, :3] = [[c, -s_, 0], [s_, c, 0], [0, 0, 1]]
    boxes = [
        RrdBox("left finger", pose, np.array([-0.01, 0.0, 0.0]), np.array([0.01, 0.02, 0.05])),
        RrdBox("palm", np.eye(4), np.zeros(3), np.array([0.02, 0.08, 0.01])),
    ]
    path = write_views_rrd(tmp_path / "b.rrd", views, boxes=boxes)
    s = rrd_summary(path)
    grasp = sorted(e for e in s["entities"] if e.startswith("world/grasp/"))
    assert grasp == ["world/grasp/left\\ finger", "world/grasp/palm"]  # rerun escapes the space
    centers = read_rows(path, "world/grasp/left\\ finger", "Boxes3D:centers")
    halves = read_rows(path, "world/grasp/left\\ finger", "Boxes3D:half_sizes")
    trans = read_rows(path, "world/grasp/left\\ finger", "Transform3D:translation")
    mats = read_rows(path, "world/grasp/left\\ finger", "Transform3D:mat3x3")
    assert list(centers) == [2] and list(trans) == [2]  # last view step only
    np.testing.assert_allclose(centers[2], [0.0, 0.01, 0.025], atol=1e-7)
    np.testing.assert_allclose(halves[2], [0.01, 0.01, 0.025], atol=1e-7)
    np.testing.assert_allclose(trans[2], [0.1, -0.2, 0.3], atol=1e-7)
    np.testing.assert_allclose(mats[2].reshape(3, 3).T, pose[:3, :3], atol=1e-6)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("camera_pose", np.eye(3), r"camera_pose must be a \(4, 4\)"),
        ("camera_pose", np.eye(4)[:3], r"camera_pose must be a \(4, 4\)"),
        ("camera_pose", np.diag([2.0, 1.0, 1.0, 1.0]), "camera_pose rotation block is not a proper rotation"),
        ("depth", np.zeros((8, 6)), r"depth must be 2-D with shape \(height, width\) = \(6, 8\)"),
        ("depth", np.zeros((6, 8, 1)), "depth must be 2-D"),
        ("depth", np.zeros(48), "depth must be 2-D"),
        ("K", np.eye(4), r"K must have shape \(3, 3\)"),
        ("object_points", np.zeros((5, 2)), r"object_points must have shape \(N, 3\)"),
        ("unexplored_points", np.zeros(3), r"unexplored_points must have shape \(N, 3\)"),
        ("width", 0, "width must be a positive int"),
    ],
)
def test_bad_inputs_raise(tmp_path: Path, field: str, value: object, match: str) -> None:
    views = make_views(width=8, height=6)
    setattr(views[1], field, value)
    path = tmp_path / "bad.rrd"
    with pytest.raises(ValueError, match=r"views\[1\]\." + match):
        write_views_rrd(path, views)
    assert not path.exists(), "validation must happen before the file is created"


def test_bad_arguments_raise(tmp_path: Path) -> None:
    views = make_views(width=8, height=6)
    with pytest.raises(ValueError, match="at least one"):
        write_views_rrd(tmp_path / "a.rrd", [])
    with pytest.raises(ValueError, match="max_unexplored"):
        write_views_rrd(tmp_path / "a.rrd", views, max_unexplored=0)
    with pytest.raises(ValueError, match="table_points"):
        write_views_rrd(tmp_path / "a.rrd", views, table_points=np.zeros((4, 4)))
    box = RrdBox("b", np.eye(4), np.ones(3), np.zeros(3))
    with pytest.raises(ValueError, match="max_corner >= min_corner"):
        write_views_rrd(tmp_path / "a.rrd", views, boxes=[box])
    with pytest.raises(ValueError, match="label must be a non-empty str"):
        write_views_rrd(tmp_path / "a.rrd", views, boxes=[RrdBox("", np.eye(4), np.zeros(3), np.ones(3))])
    ok = RrdBox("b", np.eye(4), np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="unique"):
        write_views_rrd(tmp_path / "a.rrd", views, boxes=[ok, ok])
    assert not (tmp_path / "a.rrd").exists()


def test_sequential_recordings_are_independent(tmp_path: Path) -> None:
    first = make_views(seed=1, n_obj=(11, 12, 13), n_unx=(21, 22, 23), width=8, height=6)
    second = make_views(2, seed=2, n_obj=(31, 32), n_unx=(41, 42), width=8, height=6)
    p1 = write_views_rrd(tmp_path / "one.rrd", first, table_points=np.zeros((3, 3)),
                         boxes=[RrdBox("g", np.eye(4), np.zeros(3), np.ones(3))])
    p2 = write_views_rrd(tmp_path / "two.rrd", second)
    s1, s2 = rrd_summary(p1), rrd_summary(p2)
    assert s1["recording_id"] != s2["recording_id"]
    assert s1["point_counts"]["world/object"] == [11, 12, 13]
    assert s2["steps"] == [0, 1]
    assert s2["point_counts"] == {"world/object": [31, 32], "world/unexplored": [41, 42]}
    assert s2["log_texts"] == [[second[0].label], [second[1].label]]
    assert "world/table" not in s2["entities"] and "world/grasp/g" not in s2["entities"]
    # Rewriting the first file replaces it (no appended data from the earlier write).
    p1b = write_views_rrd(tmp_path / "one.rrd", second)
    s1b = rrd_summary(p1b)
    assert s1b["point_counts"]["world/object"] == [31, 32] and "world/table" not in s1b["entities"]


def test_concurrent_recordings_do_not_interfere(tmp_path: Path) -> None:
    n = 4
    sets = [make_views(seed=10 + k, n_obj=(5 + k, 50 + k, 500 + k), n_unx=(7 + k, 70 + k, 700 + k), width=16,
                       height=12) for k in range(n)]
    errors: list[BaseException] = []

    def work(k: int) -> None:
        try:
            write_views_rrd(tmp_path / f"c{k}.rrd", sets[k], application_id=f"app{k}")
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for k in range(n):
        s = rrd_summary(tmp_path / f"c{k}.rrd")
        assert s["application_id"] == f"app{k}"
        assert s["point_counts"]["world/object"] == [5 + k, 50 + k, 500 + k]
        assert s["point_counts"]["world/unexplored"] == [7 + k, 70 + k, 700 + k]
        assert s["log_texts"] == [[v.label] for v in sets[k]]


def test_disabled_rerun_is_an_error_not_a_stale_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    views = make_views(width=8, height=6)
    path = write_views_rrd(tmp_path / "x.rrd", views)
    old_id = rrd_summary(path)["recording_id"]
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(RuntimeError, match="expected only"):
        write_views_rrd(path, views)  # nothing written; the old file must not pass as the new one
    with pytest.raises(RuntimeError, match="did not write"):
        write_views_rrd(tmp_path / "y.rrd", views)
    monkeypatch.delenv("RERUN")
    assert rrd_summary(write_views_rrd(path, views))["recording_id"] != old_id
