"""Physics grasp trials (avlib.sim.trial): a free-floating Panda hand grasps, lifts, rotates and shakes objects."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pytest

from avlib.sim import hand
from avlib.sim.scene import Scene
from avlib.sim.trial import TrialResult, try_grasp


@dataclass
class Grasp:
    """Minimal stand-in for avlib.grasp's grasp: hand_pose, width, contacts, centre."""

    hand_pose: np.ndarray
    width: float
    contacts: np.ndarray
    centre: np.ndarray


def make_grasp(centre, approach, closing, contact_distance) -> Grasp:
    """Hand frame: z = approach, y = closing axis (made orthogonal to z), origin 0.1031 m behind the centre."""
    z = np.asarray(approach, float)
    z = z / np.linalg.norm(z)
    y = np.asarray(closing, float)
    y = y - z * (y @ z)
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    c = np.asarray(centre, float)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = c - hand.GRASP_CENTRE_Z * z
    contacts = np.stack([c + y * contact_distance / 2, c - y * contact_distance / 2])
    return Grasp(T, contact_distance + 0.0075, contacts, c)


@pytest.fixture(scope="module")
def cube():
    with Scene("prism_6x6x6", yaw_deg=20.0) as s:
        yield s


def cube_centre(scene) -> np.ndarray:
    v = scene.object_vertices_world()
    return (v.min(0) + v.max(0)) / 2


def topdown_cube(scene, offset=(0.0, 0.0, 0.0)) -> Grasp:
    """Top-down grasp across two 6 cm faces (closing along the cube's own x axis), centre at mid-height."""
    return make_grasp(cube_centre(scene) + np.asarray(offset), [0, 0, -1], scene.object_pose[:3, 0], 0.06)


@pytest.fixture(scope="module")
def cube_result(cube) -> TrialResult:
    return try_grasp(cube, topdown_cube(cube), seed=3)


def test_topdown_cube_passes_all_stages(cube, cube_result):
    r = cube_result
    assert (r.lift, r.rotate, r.shake) == (True, True, True), r
    assert r.reason == "ok" and r.failed_stage is None and r.success
    assert r.object_displacement < 0.01
    assert 5.0 < r.sim_seconds < 12.0
    assert r.to_json() == {"lift": True, "rotate": True, "shake": True, "reason": "ok"}
    assert abs(r.details["closed_width"] - 0.06) < 0.006  # fingers stopped on the faces (pybullet margins ~1 mm)


def test_same_seed_same_result(cube, cube_result):
    again = try_grasp(cube, topdown_cube(cube), seed=3)
    assert again == cube_result  # dataclass equality: every field and detail, bit for bit
    assert cube_result.details["friction_scale"] != 1.0  # non-zero seeds perturb the object's friction


def test_grasp_beside_the_object_closes_on_nothing(cube):
    # centre 5 cm beside the cube's face, along the hand x axis (the fingers straddle empty table)
    g = topdown_cube(cube)
    g = topdown_cube(cube, offset=g.hand_pose[:3, 0] * (0.03 + 0.05))
    r = try_grasp(cube, g)
    assert not (r.lift or r.rotate or r.shake)
    assert r.failed_stage in ("close", "lift")
    assert "no contact" in r.reason
    assert r.to_json()["reason"] == r.reason


def test_approach_into_the_table_fails_cleanly(cube):
    # top-down onto an empty part of the table with the centre 3 mm above it: the fingertips (9.2 mm beyond the
    # centre) hit the table on the way in
    c = cube_centre(cube)
    spot = np.array([c[0] - 0.12, c[1] + 0.15, cube.table_centre[2] + 0.003])
    t0 = time.perf_counter()
    r = try_grasp(cube, make_grasp(spot, [0, 0, -1], [1, 0, 0], 0.05))
    assert time.perf_counter() - t0 < 5
    assert r.failed_stage == "approach" and not r.lift
    assert r.reason.startswith("fingers collided with the table on approach"), r.reason
    assert r.object_displacement < 0.005
    # approach from below: the pre-grasp pose is inside the table
    r = try_grasp(cube, make_grasp(c, [0, 0, 1], [1, 0, 0], 0.06))
    assert r.failed_stage == "start" and not r.lift
    assert "table" in r.reason and "through the table" in r.reason


def test_scene_client_untouched(cube):
    import pybullet as pb

    before = pb.getBasePositionAndOrientation(cube.object_id, physicsClientId=cube.client)
    pose = cube.object_pose.copy()
    try_grasp(cube, topdown_cube(cube), lift=0.02, rotate_deg=10, shake_s=0.25)
    assert pb.getBasePositionAndOrientation(cube.object_id, physicsClientId=cube.client) == before
    assert np.array_equal(cube.object_pose, pose)
    assert pb.getNumBodies(physicsClientId=cube.client) == 2


def test_bad_hand_pose_raises(cube):
    g = topdown_cube(cube)
    g.hand_pose = g.hand_pose.copy()
    g.hand_pose[:3, :3] *= 2
    with pytest.raises(ValueError, match="rotation"):
        try_grasp(cube, g)


def test_hand_urdf_frame_matches_our_hand_frame():
    import pybullet as pb

    c = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(hand.hand_urdf()), [0, 0, 0], [0, 0, 0, 1], physicsClientId=c)
        assert pb.getNumJoints(body, physicsClientId=c) == 2
        assert pb.getBasePositionAndOrientation(body, physicsClientId=c)[0] == (0.0, 0.0, 0.0)  # inertial = link
        lows = {}
        for q in (0.0, 0.0337):
            for j in (hand.LEFT, hand.RIGHT):
                pb.resetJointState(body, j, q, physicsClientId=c)
            for j, sign in ((hand.LEFT, 1), (hand.RIGHT, -1)):  # finger frames at (0, +-q, 0.0584), axes = hand axes
                pos, orn = pb.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=c)[4:6]
                assert np.allclose(pos, [0.0, sign * q, hand.FINGER_BASE_Z], atol=1e-9)
            pb.performCollisionDetection(physicsClientId=c)
            lo_l, hi_l = map(np.asarray, pb.getAABB(body, hand.LEFT, physicsClientId=c))
            lo_r, hi_r = map(np.asarray, pb.getAABB(body, hand.RIGHT, physicsClientId=c))
            lows[q] = (lo_l[1], hi_r[1])
            # left finger on +y, right (mesh turned 180 deg about z) on -y; pads span z 0.0584..0.1123
            # (pybullet AABBs carry a ~4 mm margin)
            assert abs(lo_l[1] - q) < 0.005 and abs(hi_r[1] + q) < 0.005
            assert abs(lo_l[2] - hand.FINGER_BASE_Z) < 0.005 and abs(hi_l[2] - hand.FINGERTIP_Z) < 0.005
            assert abs(hi_l[0]) < 0.016 and abs(lo_r[0]) < 0.016
        assert np.allclose(np.subtract(lows[0.0337], lows[0.0]), [0.0337, -0.0337])  # opening width = 2 q
        lo, hi = map(np.asarray, pb.getAABB(body, -1, physicsClientId=c))
        assert abs(hi[2] - 0.066) < 0.005  # palm face at z 0.066, just behind the finger bases (0.0584)
    finally:
        pb.disconnect(physicsClientId=c)


def test_procedural_objects_use_their_convex_parts(cube):
    files = hand.collision_files(cube.spec)
    assert files == [p for p in cube.spec.part_paths] and files


def test_vhacd_cache(ycb_root, tmp_path, monkeypatch):
    from avlib.sim.objects import get_object

    monkeypatch.setenv("AVLIB_ASSETS", str(tmp_path))
    spec = get_object("005_tomato_soup_can", ycb_root)
    coarse = dict(hand.VHACD_PARAMS, resolution=100_000)  # 10x quicker to build than the default
    out = hand.vhacd_decomposition(spec, params=coarse)
    assert out == tmp_path / "vhacd" / "005_tomato_soup_can.obj" and out.stat().st_size > 0
    assert any(line.startswith("o ") for line in out.read_text().splitlines())
    mtime = out.stat().st_mtime_ns
    time.sleep(0.01)
    t0 = time.perf_counter()
    assert hand.vhacd_decomposition(spec, params=coarse) == out
    assert time.perf_counter() - t0 < 0.5
    assert out.stat().st_mtime_ns == mtime  # not recomputed
    # other parameters -> another key -> recomputed
    hand.vhacd_decomposition(spec, params=dict(hand.VHACD_PARAMS, resolution=50_000))
    assert out.stat().st_mtime_ns != mtime


def test_obj_parts_reads_groups_and_fans_polygons(tmp_path):
    f = tmp_path / "parts.obj"
    f.write_text("# two parts\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nvt 0 0\nf 1 2 3\no a\nf 1 2 3 4 # quad\n"
                 "o b\nf 1/1 2/2 3/3\nf -1//1 -2//1 -3//1\n")
    parts = hand.obj_parts(f)
    assert [len(F) for _, F in parts] == [1, 2, 2]  # faces before any `o`: a part; the quad fanned into two
    assert parts[1][1].tolist() == [[0, 1, 2], [0, 2, 3]] and parts[2][1][1].tolist() == [3, 2, 1]  # -1 = last
    assert all(V.shape == (4, 3) for V, _ in parts)


def _l_prism_obj(path, h=0.01):
    """A closed L-shaped prism (cm-sized: legs 4 x 1 cm, 1 cm high) as an OBJ; returns its vertices and faces."""
    xy = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 4], [0, 4]], float) / 100
    tris = [(0, 1, 2), (0, 2, 3), (0, 3, 5), (3, 4, 5)]  # the L's floor plan, counter-clockwise
    V = np.vstack([np.c_[xy, np.zeros(6)], np.c_[xy, np.full(6, h)]])
    F = [(a, c, b) for a, b, c in tris] + [(a + 6, b + 6, c + 6) for a, b, c in tris]
    for k in range(6):
        m = (k + 1) % 6
        F += [(k, m, m + 6), (k, m + 6, k + 6)]
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    return V, np.asarray(F)


def test_collision_outside_measures_how_far_parts_stick_out(tmp_path):
    """The convex hull of an L-shaped prism sticks out of it by up to the distance from the middle of the hull's
    diagonal face, (2.5, 2.5) cm, to the legs' inner faces (y = 1 cm, x = 1 cm): 1.5 cm; a part inside the L, not
    at all."""
    from types import SimpleNamespace

    import trimesh

    V, F = _l_prism_obj(tmp_path / "l.obj")
    spec = SimpleNamespace(id="l_prism", mesh_path=tmp_path / "l.obj")
    hull = trimesh.Trimesh(V, F).convex_hull
    hull.export(tmp_path / "hull.obj")
    d = hand.collision_outside(spec, [tmp_path / "hull.obj"], n=20000)
    assert 0.0145 < d.max() <= 0.0151 and np.median(d) < 0.005  # most of the hull lies on the L's own faces
    inner = trimesh.creation.box(extents=(0.03, 0.008, 0.008))
    inner.apply_translation((0.02, 0.005, 0.005))  # inside the long leg
    inner.export(tmp_path / "inner.obj")
    assert hand.collision_outside(spec, [tmp_path / "inner.obj"], n=2000).max() == 0.0


def test_vhacd_parts_of_the_spray_bottle_stay_within_14mm(ycb_root):
    """At 1e5 voxels the bottle's parts reached 17.3 mm outside its surface (99th percentile 14.5 mm) and blocked
    grasps that fit the mesh (docs/choices.md C28); at our resolution 11.4 mm (6.6 mm)."""
    from avlib.sim.objects import get_object

    d = hand.collision_outside(get_object("022_windex_bottle", ycb_root))
    assert d.max() < 0.014 and np.percentile(d, 99) < 0.010


def test_tomato_soup_can_topdown_side_walls_lift(ycb_root):
    with Scene("005_tomato_soup_can", yaw_deg=30.0, ycb_root=ycb_root) as s:
        v = s.object_vertices_world()
        top = v[:, 2].max()
        band = v[(v[:, 2] > top - 0.035) & (v[:, 2] < top - 0.01)]
        ctr = (band.min(0) + band.max(0)) / 2
        diam = float((band.max(0) - band.min(0))[1])
        g = make_grasp([ctr[0], ctr[1], top - 0.02], [0, 0, -1], [0, 1, 0], diam)
        r = try_grasp(s, g)
        assert r.lift, r
        assert r.details["closed_width"] > 0.06
