"""Object catalogue: YCB discovery, procedural objects, clear errors."""
from pathlib import Path

import numpy as np
import pytest

from avlib.sim import objects as ob
from avlib.sim.objects import ObjectError, available_objects, get_object, load_mesh


def test_procedural_objects_are_always_available(monkeypatch, tmp_path):
    monkeypatch.delenv("AVLIB_YCB_ROOT", raising=False)
    monkeypatch.setenv("AVLIB_ASSETS", str(tmp_path))
    ids = available_objects()
    assert ids[:3] == ["prism_6x6x6", "prism_10x8x4", "prism_20x6x5"]
    for name in ("cinder_block", "door_handle", "gasket", "lego_2x4_stack", "lego_l_assembly"):
        assert name in ids
    spec = get_object("prism_20x6x5")
    assert len(spec.poses) == 3 and spec.mass == pytest.approx(2.46)
    mesh = load_mesh(spec)
    assert np.allclose(mesh.extents, [0.20, 0.06, 0.05], atol=1e-9)
    assert spec.mesh_path.is_relative_to(tmp_path)


def test_ycb_catalogue(ycb_root):
    ids = ob.ycb_ids(ycb_root)
    for oid in ob.PAPER12:
        assert oid in ids
    spec = get_object("008_pudding_box", ycb_root)
    assert spec.poses[0].roll == pytest.approx(-1.468) and spec.poses[0].pitch == pytest.approx(1.0788)
    assert spec.poses[0].yaw_key == "0-179"
    assert spec.role == "test"
    assert available_objects(ycb_root)[:len(ids)] == ids  # YCB first, then procedural


def test_unknown_id_lists_what_is_available(monkeypatch):
    monkeypatch.delenv("AVLIB_YCB_ROOT", raising=False)
    with pytest.raises(ObjectError) as err:
        get_object("no_such_thing")
    assert "prism_10x8x4" in str(err.value) and "AVLIB_YCB_ROOT" in str(err.value)


def test_ycb_id_without_root_says_how_to_set_it(monkeypatch, tmp_path):
    monkeypatch.delenv("AVLIB_YCB_ROOT", raising=False)
    monkeypatch.setenv("AVLIB_ASSETS", str(tmp_path))  # no assets/ycb there
    with pytest.raises(ObjectError, match="no YCB root is set.*AVLIB_YCB_ROOT.*fetch-ycb"):
        get_object("025_mug")


def test_missing_root_folder_is_reported(monkeypatch, tmp_path):
    monkeypatch.setenv("AVLIB_YCB_ROOT", str(tmp_path / "nowhere"))
    with pytest.raises(ObjectError, match="is not a folder"):
        available_objects()


def _write_obj(path: Path, mesh) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)


def test_other_ycb_objects_rest_as_scanned_then_on_their_hull_faces(tmp_path):
    import trimesh

    _write_obj(tmp_path / "999_widget" / "google_16k" / "textured.obj", trimesh.creation.box((0.05, 0.04, 0.03)))
    from avlib.geometry import euler_zyx

    spec = get_object("999_widget", tmp_path)
    assert spec.source == "ycb" and len(spec.poses) == 4  # as scanned, then three more faces of the box
    p = spec.poses[0]
    assert (p.roll, p.pitch, p.yaw_min, p.yaw_max) == (0, 0, 0, 359)
    ups = [euler_zyx(0.0, q.pitch, q.roll).T @ np.array([0.0, 0.0, 1.0]) for q in spec.poses]
    for up in ups:  # each rests on a face: its up direction is a box axis
        assert np.isclose(np.abs(up).max(), 1.0, atol=1e-6)
    assert len({tuple(np.round(u, 3)) for u in ups}) == 4
    assert "999_widget" in available_objects(tmp_path)


@pytest.mark.parametrize("content", [b"", b"this is not a mesh\n\x00\x01garbage", b"v 0 0 0\nv 1 nan 0\nf 1 2 3\n"])
def test_corrupt_mesh_gives_clear_error(tmp_path, content):
    f = tmp_path / "003_cracker_box" / "google_16k" / "textured.obj"
    f.parent.mkdir(parents=True)
    f.write_bytes(content)
    spec = get_object("003_cracker_box", tmp_path)
    with pytest.raises(ObjectError, match="fetch-ycb --objects 003_cracker_box"):
        load_mesh(spec)


def test_a_mesh_file_changed_after_loading_is_read_again(tmp_path):
    import os

    import trimesh

    f = tmp_path / "999_widget" / "google_16k" / "textured.obj"
    _write_obj(f, trimesh.creation.box((0.05, 0.04, 0.03)))
    spec = get_object("999_widget", tmp_path)
    first = load_mesh(spec)
    again = load_mesh(spec)  # from the process's mesh cache: equal, and a separate object
    assert np.array_equal(first.vertices, again.vertices) and np.array_equal(first.faces, again.faces)
    again.vertices[0] += 1.0
    assert np.array_equal(load_mesh(spec).vertices, first.vertices)
    _write_obj(f, trimesh.creation.box((0.10, 0.04, 0.03)))
    os.utime(f, ns=(1, 1))  # a new modification time even on a coarse clock
    ext = np.ptp(load_mesh(spec).vertices, axis=0)
    assert ext[0] == pytest.approx(0.10)
    f.write_bytes(b"this is not a mesh\n\x00garbage")
    with pytest.raises(ObjectError, match="could not be read|no triangles"):
        load_mesh(spec)


def test_resolve_object_lists(ycb_root):
    assert ob.resolve_objects("paper12", ycb_root) == list(ob.PAPER12)
    assert ob.resolve_objects("train", ycb_root)[0] == "prism_6x6x6"
    assert ob.resolve_objects("devset", ycb_root) == list(ob.DEVSET) and len(ob.DEVSET) == 8
    if (ycb_root / "061_foam_brick").is_dir():  # the shared root (CI) holds the development set
        assert set(ob.DEVSET) <= set(ob.available_objects(ycb_root))
    with pytest.raises(ObjectError):
        ob.resolve_objects("025_mug,bogus", ycb_root)


def test_bad_pose_index():
    spec = get_object("prism_6x6x6")
    with pytest.raises(ObjectError, match="indices 0..0"):
        spec.pose(3)


def _truncated_mug(ycb_root, tmp_path, keep=0.88):
    """A YCB root whose 025_mug mesh lost its last 12 % of faces."""
    root = tmp_path / "ycb"
    (root / "025_mug" / "google_16k").mkdir(parents=True)
    lines = (ycb_root / "025_mug" / "google_16k" / "textured.obj").read_text().splitlines(keepends=True)
    faces = [i for i, ln in enumerate(lines) if ln.startswith("f ")]
    cut = set(faces[int(keep * len(faces)):])
    (root / "025_mug" / "google_16k" / "textured.obj").write_text("".join(ln for i, ln in enumerate(lines)
                                                                         if i not in cut))
    return root


def test_open_edges_find_the_holes_of_a_truncated_mesh(ycb_root, tmp_path):
    from avlib.sim.objects import check_meshes, open_edges

    assert open_edges(load_mesh(get_object("025_mug", ycb_root))) == 0
    assert open_edges(load_mesh(get_object("prism_10x8x4"))) == 0
    root = _truncated_mug(ycb_root, tmp_path)
    rec = check_meshes(["025_mug"], root)["025_mug"]
    assert rec["open_edges"] > 50 and rec["path"].startswith(str(root)) and len(rec["sha256"]) == 64


def test_bench_notes_a_mesh_with_holes_before_it_runs(ycb_root, tmp_path, monkeypatch, capsys):
    from avlib.cli import main

    monkeypatch.setenv("AVLIB_YCB_ROOT", str(_truncated_mug(ycb_root, tmp_path)))
    assert main(["bench", "--objects", "025_mug", "--poses", "1", "--policies", "nope", "--out",
                 str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "note: the mesh of 025_mug" in err and "is not closed" in err and "unknown policy 'nope'" in err


def test_a_novel_object_that_falls_over_as_scanned_gets_resting_poses(ycb_root, monkeypatch):
    """022_windex_bottle (not in the paper's list) falls over as scanned (upright, on a 2-3 cm wide base); its
    listed poses are the scanned one, then its hull's resting poses: each one's up direction is the hull's, at
    least one of them stands, and the scanned pose still fails with a SettleError that names it."""
    import trimesh

    from avlib.geometry import euler_zyx
    from avlib.sim.objects import centre_of_mass, get_object, load_mesh
    from avlib.sim.scene import Scene, SettleError, first_settled_scene

    monkeypatch.setenv("AVLIB_YCB_ROOT", str(ycb_root))
    spec = get_object("022_windex_bottle")
    assert len(spec.poses) >= 2 and spec.poses[0].roll == 0 and spec.poses[0].pitch == 0
    mesh = load_mesh(spec)
    T, _ = trimesh.poses.compute_stable_poses(mesh, center_mass=centre_of_mass(spec, mesh), n_samples=1)
    hull_ups = [np.asarray(t)[2, :3] for t in T]
    for p in spec.poses[1:]:
        up = euler_zyx(0.3, p.pitch, p.roll).T @ np.array([0.0, 0.0, 1.0])  # mesh-frame up, any yaw
        assert max(float(up @ u) for u in hull_ups) > 0.9999
    with pytest.raises(SettleError, match="pose 0"):
        Scene("022_windex_bottle", yaw_deg=0.0, pose_index=0)
    with Scene("022_windex_bottle", yaw_deg=0.0, pose_index=1) as scene:
        assert scene.object_vertices_world()[:, 2].min() > scene.table_centre[2] - 0.005
    with first_settled_scene("022_windex_bottle", 0.0) as scene:  # skips the pose that falls
        assert scene.pose_index == 1


def test_a_corrupt_novel_mesh_gets_its_scanned_pose_and_a_clear_error_on_load(tmp_path):
    f = tmp_path / "999_widget" / "google_16k" / "textured.obj"
    f.parent.mkdir(parents=True)
    f.write_bytes(b"this is not a mesh\n\x00\x01garbage")
    spec = get_object("999_widget", tmp_path)
    assert len(spec.poses) == 1 and (spec.poses[0].roll, spec.poses[0].pitch) == (0, 0)
    with pytest.raises(ObjectError, match="999_widget"):
        load_mesh(spec)


def test_a_novel_mesh_whose_com_lies_outside_its_hull_keeps_the_scanned_pose_only(tmp_path):
    """An open tetrahedron (not watertight: the COM is its bbox centre, outside the solid) rests nowhere; trimesh's
    resting-pose search would not end on it, so only the scanned pose is listed."""
    f = tmp_path / "999_tetra" / "google_16k" / "textured.obj"
    f.parent.mkdir(parents=True)
    f.write_bytes(b"v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    spec = get_object("999_tetra", tmp_path)
    assert len(spec.poses) == 1
