"""Tests for avlib.sim.procedural: convex parts, dimensions, holes, assets on disk, resting stability."""
from __future__ import annotations

import json
import os
import threading
from pathlib import Path

import numpy as np
import pytest
import trimesh

from avlib.sim import procedural as P

NAMES = sorted(P.BUILDERS)
EXPECTED_NAMES = {
    "prism_6x6x6", "prism_10x8x4", "prism_20x6x5", "door_handle", "gasket", "cinder_block",
    "lego_2x4_stack", "lego_l_assembly",
}


def _inside(part: trimesh.Trimesh, points: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Strict containment in a convex mesh: the point is behind every face plane by more than eps."""
    v0 = part.vertices[part.faces[:, 0]]
    signed = np.einsum("fk,pfk->pf", part.face_normals, points[:, None, :] - v0[None, :, :])
    return signed.max(axis=1) < -eps


def _inside_any(obj: P.ProceduralObject, points: np.ndarray) -> np.ndarray:
    return np.any([_inside(p, points) for p in obj.parts], axis=0)


def test_builder_names_are_the_fixed_ones():
    assert set(P.BUILDERS) == EXPECTED_NAMES


@pytest.mark.parametrize("name", NAMES)
def test_parts_are_watertight_convex_and_bbox_centred(name):
    obj = P.build(name)
    assert obj.name == name
    assert obj.mass > 0
    for part in obj.parts:
        assert part.is_watertight
        assert part.is_convex
        assert part.volume > 0
    lo, hi = obj.mesh.bounds
    np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-9)
    assert len(obj.mesh.faces) == sum(len(p.faces) for p in obj.parts)
    np.testing.assert_allclose(obj.extents, hi - lo, atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_builders_are_deterministic(name):
    a, b = P.build(name), P.build(name)
    assert len(a.parts) == len(b.parts)
    for pa, pb in zip(a.parts, b.parts):
        np.testing.assert_array_equal(pa.vertices, pb.vertices)
        np.testing.assert_array_equal(pa.faces, pb.faces)


@pytest.mark.parametrize("name", NAMES)
def test_parts_do_not_overlap(name):
    """No point lies strictly inside two parts, so volume and centre of mass are exact."""
    obj = P.build(name)
    rng = np.random.default_rng(0)
    lo, hi = obj.mesh.bounds
    pts = rng.uniform(lo, hi, size=(4000, 3))
    counts = np.sum([_inside(p, pts) for p in obj.parts], axis=0)
    assert counts.max() <= 1
    assert counts.sum() > 0  # the sampling does hit the object
    np.testing.assert_allclose(obj.volume, sum(p.volume for p in obj.parts))


@pytest.mark.parametrize(
    "name, size, mass",
    [
        ("prism_6x6x6", (0.06, 0.06, 0.06), 0.8856),
        ("prism_10x8x4", (0.10, 0.08, 0.04), 1.312),
        ("prism_20x6x5", (0.20, 0.06, 0.05), 2.46),
    ],
)
def test_prisms_match_original_boxes(name, size, mass):
    obj = P.build(name)
    assert len(obj.parts) == 1
    lo, hi = obj.mesh.bounds
    np.testing.assert_allclose(lo, -np.array(size) / 2, atol=1e-9)
    np.testing.assert_allclose(hi, np.array(size) / 2, atol=1e-9)
    assert obj.mass == pytest.approx(mass)
    assert obj.volume == pytest.approx(np.prod(size), rel=1e-9)


def test_gasket_has_a_hole_and_a_solid_ring():
    obj = P.build("gasket")
    np.testing.assert_allclose(obj.extents, (0.08, 0.08, 0.015), atol=1e-9)
    angles = np.linspace(0, 2 * np.pi, 13)[:-1] + 0.1
    ring = np.c_[0.0325 * np.cos(angles), 0.0325 * np.sin(angles), np.zeros_like(angles)]
    assert _inside_any(obj, ring).all()
    hole = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, -0.02, 0.005]])
    assert not _inside_any(obj, hole).any()
    assert not _inside_any(obj, np.array([[0.0, 0.0415, 0.0], [0.0325, 0.0, 0.008]])).any()  # beyond / above
    assert (np.sum([_inside(p, ring) for p in obj.parts], axis=0) == 1).all()  # each in exactly one wedge
    assert obj.mass == pytest.approx(0.05)


def test_cinder_block_dimensions_and_hollow_cores():
    obj = P.build("cinder_block")
    np.testing.assert_allclose(obj.extents, (0.435, 0.203, 0.203), atol=1e-9)
    assert len(obj.parts) == 5
    w = 0.034
    core_x = (0.435 - 3 * w) / 2
    xc = w / 2 + core_x / 2  # core centres at x = +-xc
    cores = np.array([[xc, 0, 0], [-xc, 0, 0], [xc, 0.06, 0.09], [-xc - 0.07, -0.06, -0.09]])
    assert not _inside_any(obj, cores).any()
    walls = np.array([[0, 0.09, 0], [0, -0.09, 0.1], [0, 0, 0], [0.2, 0, 0], [-0.2, 0.05, -0.1]])
    assert _inside_any(obj, walls).all()
    expected_volume = (2 * 0.435 * w + 3 * w * (0.203 - 2 * w)) * 0.203
    assert obj.volume == pytest.approx(expected_volume, rel=1e-9)
    assert obj.mass == pytest.approx(5.0)


def test_door_handle_layout():
    obj = P.build("door_handle")
    rosette, neck, bar = obj.parts
    assert len(obj.parts) == 3
    # part sizes: rosette 5.5 cm diameter x 1 cm, neck 2 cm x 5 cm, bar 12 cm long (along y)
    assert rosette.volume == pytest.approx(np.pi * 0.0275**2 * 0.010, rel=0.01)
    assert neck.volume == pytest.approx(np.pi * 0.010**2 * 0.050, rel=0.01)
    assert bar.volume == pytest.approx(0.120 * 0.020 * 0.015, rel=1e-9)
    assert np.ptp(bar.vertices[:, 1]) == pytest.approx(0.120)
    # lying on its side: the neck axis is about 15 deg from horizontal, the object is low and wide
    axis = neck.center_mass - rosette.center_mass
    tilt = np.degrees(np.arcsin(abs(axis[2]) / np.linalg.norm(axis)))
    assert 10 < tilt < 20
    assert obj.extents[2] < 0.06 and obj.extents[1] > 0.12
    # it rests on both the rosette and the bar (both reach the bottom plane)
    zmin = obj.mesh.bounds[0, 2]
    assert rosette.vertices[:, 2].min() == pytest.approx(zmin, abs=1e-9)
    assert bar.vertices[:, 2].min() == pytest.approx(zmin, abs=1e-9)
    assert neck.vertices[:, 2].min() > zmin + 1e-3
    assert 0.25 <= obj.mass <= 0.35


@pytest.mark.parametrize("name, n_bricks, n_studs", [("lego_2x4_stack", 2, 12), ("lego_l_assembly", 3, 12)])
def test_lego_assemblies(name, n_bricks, n_studs):
    obj = P.build(name)
    assert len(obj.parts) == n_bricks + n_studs
    assert max(obj.extents[:2]) <= 0.15
    assert obj.extents[2] == pytest.approx(2 * P.LEGO_HEIGHT + P.LEGO_STUD_HEIGHT)
    assert 0.1 <= obj.mass <= 0.3
    studs = [p for p in obj.parts if p.volume < 1e-6]
    assert len(studs) == n_studs
    for s in studs:
        assert np.ptp(s.vertices[:, 2]) == pytest.approx(P.LEGO_STUD_HEIGHT)
        assert np.ptp(s.vertices[:, 0]) == pytest.approx(P.LEGO_STUD_DIAMETER, rel=0.01)


def test_lego_l_footprint_is_an_l():
    obj = P.build("lego_l_assembly")
    lo, hi = obj.mesh.bounds
    pitch = P.LEGO_PITCH
    z = lo[2] + P.LEGO_HEIGHT / 2  # bottom layer
    occupied = lambda i, j: bool(_inside_any(obj, np.array([[lo[0] + (i + 0.5) * pitch, lo[1] + (j + 0.5) * pitch, z]]))[0])  # noqa: E731
    grid = {(i, j): occupied(i, j) for i in range(4) for j in range(4)}
    assert sum(grid.values()) == 12
    assert not any(grid[(i, j)] for i in (2, 3) for j in (2, 3))  # the missing corner of the L


def test_unknown_name_lists_available():
    with pytest.raises(ValueError, match="available") as exc:
        P.build("prism_1x1x1")
    for name in NAMES:
        assert name in str(exc.value)
    with pytest.raises(ValueError, match="prism_6x6x6"):
        P.write_assets("nope", Path("/nonexistent-avlib-dir"))


def test_non_convex_part_is_rejected():
    two_boxes = trimesh.util.concatenate([P._box((0.01, 0.01, 0.01)), P._box((0.01, 0.01, 0.01), (0.05, 0, 0))])
    with pytest.raises(ValueError, match="convex"):
        P.ProceduralObject("bad", (two_boxes,), 1.0, "two separate boxes")
    with pytest.raises(ValueError, match="mass"):
        P.ProceduralObject("bad", (P._box((0.01, 0.01, 0.01)),), 0.0, "massless")


@pytest.mark.parametrize("name", ["prism_10x8x4", "gasket", "door_handle"])
def test_write_assets_roundtrip_and_cache(tmp_path, name):
    obj = P.build(name)
    mesh_path = P.write_assets(name, tmp_path)
    folder = tmp_path / "procedural" / name
    assert mesh_path == folder / "mesh.obj"
    loaded = trimesh.load(mesh_path, force="mesh")
    np.testing.assert_allclose(loaded.bounds, obj.mesh.bounds, atol=1e-9)
    for k, part in enumerate(obj.parts):
        lp = trimesh.load(folder / f"part_{k}.obj", force="mesh")
        np.testing.assert_allclose(lp.bounds, part.bounds, atol=1e-9)
        assert lp.is_convex
        assert lp.volume == pytest.approx(part.volume, rel=1e-6)
    assert not (folder / f"part_{len(obj.parts)}.obj").exists()
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["version"] == P.ASSET_VERSION
    assert set(manifest["sha256"]) == {"mesh.obj"} | {f"part_{k}.obj" for k in range(len(obj.parts))}

    files = sorted(folder.iterdir())
    mtimes = {f: f.stat().st_mtime_ns for f in files}
    os.utime(mesh_path, ns=(1_000_000_000, 1_000_000_000))  # make a rewrite detectable even on coarse clocks
    mtimes[mesh_path] = 1_000_000_000
    assert P.write_assets(name, tmp_path) == mesh_path
    assert sorted(folder.iterdir()) == files
    assert {f: f.stat().st_mtime_ns for f in files} == mtimes


def test_write_assets_repairs_corrupted_and_stale_files(tmp_path):
    mesh_path = P.write_assets("prism_6x6x6", tmp_path)
    good = mesh_path.read_bytes()
    mesh_path.write_bytes(b"garbage")
    stale = mesh_path.parent / "part_7.obj"
    stale.write_bytes(b"left over from an older version")
    P.write_assets("prism_6x6x6", tmp_path)
    assert mesh_path.read_bytes() == good
    assert not stale.exists()


def test_write_assets_concurrent(tmp_path):
    errors: list[BaseException] = []

    def work():
        try:
            P.write_assets("lego_l_assembly", tmp_path)
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    folder = tmp_path / "procedural" / "lego_l_assembly"
    assert not [f for f in folder.iterdir() if f.name.endswith(".tmp")]
    loaded = trimesh.load(folder / "mesh.obj", force="mesh")
    np.testing.assert_allclose(loaded.bounds, P.build("lego_l_assembly").mesh.bounds, atol=1e-9)


# ------------------------------------------------------------------------------------------------
# resting stability in pybullet (compound of the convex part files)

def _drop(name: str, assets: Path, rpy=(0.0, 0.0, 0.0), steps: int = 480) -> np.ndarray:
    """Drop the object 1 mm above a plane with orientation rpy (rad); return the final roll, pitch (deg)."""
    pb = pytest.importorskip("pybullet")
    obj = P.build(name)
    P.write_assets(name, assets)
    folder = assets / "procedural" / name
    cid = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, -9.81, physicsClientId=cid)
        pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
        n, com = len(obj.parts), obj.center_mass
        col = pb.createCollisionShapeArray(
            [pb.GEOM_MESH] * n, fileNames=[str(folder / f"part_{k}.obj") for k in range(n)],
            collisionFramePositions=[(-com).tolist()] * n, physicsClientId=cid,
        )
        quat = pb.getQuaternionFromEuler(rpy)
        rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
        verts = (obj.mesh.vertices - com) @ rot.T
        body = pb.createMultiBody(obj.mass, col, basePosition=[0, 0, 0.001 - verts[:, 2].min()],
                                  baseOrientation=quat, physicsClientId=cid)
        for _ in range(steps):
            pb.stepSimulation(physicsClientId=cid)
        _, q = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
        return np.degrees(pb.getEulerFromQuaternion(q))[:2]
    finally:
        pb.disconnect(cid)


@pytest.mark.parametrize("name", NAMES)
def test_rests_stably_with_zero_roll_pitch(tmp_path, name):
    roll, pitch = _drop(name, tmp_path)
    assert abs(roll) < 1.0 and abs(pitch) < 1.0


def test_drop_harness_detects_an_unstable_pose(tmp_path):
    """Control for the test above: the door handle stood on the end of its lever falls over."""
    roll, pitch = _drop("door_handle", tmp_path, rpy=(np.pi / 2, 0.0, 0.0), steps=960)
    assert max(abs(roll - 90.0), abs(pitch)) > 10.0
