"""The renderer "convex": a closed convex mesh (the training prisms) hit where its face planes say, not through
Embree. Checked against an independent float64 ray-triangle test, against Embree, on the fall-backs (other meshes,
a table nearer than `near`) and on the generator's labels."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from avlib.config import paper
from avlib.geometry import Viewpoint, camera_pose
from avlib.sim.scene import Scene, convex_planes

VIEWS = [Viewpoint(0.0, 0.0), Viewpoint(33.0, 85.0), Viewpoint(180.0, 180.0 / 7.0)] + [
    Viewpoint(float(a), float(p)) for a in range(0, 360, 60) for p in (15.0, 45.0, 75.0)]


@pytest.fixture(scope="module")
def prism():
    with Scene("prism_20x6x5", yaw_deg=77.0, pose_index=1) as s:
        yield s


def _moeller(o: np.ndarray, d: np.ndarray, v: np.ndarray, f: np.ndarray) -> float:
    """Nearest hit distance (units of d) of the ray o + t d over triangles f of vertices v, float64; inf on a miss."""
    best = np.inf
    for a, b, c in v[f]:
        e1, e2 = b - a, c - a
        p = np.cross(d, e2)
        det = e1 @ p
        if abs(det) < 1e-18:
            continue
        s = o - a
        u = (s @ p) / det
        q = np.cross(s, e1)
        w = (d @ q) / det
        t = (e2 @ q) / det
        if u >= 0 and w >= 0 and u + w <= 1 and 0 < t < best:
            best = t
    return best


def test_a_box_has_six_outward_planes_and_other_meshes_none():
    box = trimesh.creation.box(extents=(0.1, 0.08, 0.04))
    p = convex_planes(box.vertices, box.faces)
    assert p.shape == (6, 4)
    assert np.allclose(np.abs(p[:, :3]).sum(1), 1.0)  # axis-aligned unit normals, each axis both ways
    assert np.allclose(np.sort(p[:, :3], 0), np.sort(np.vstack([np.eye(3), -np.eye(3)]), 0))
    assert np.allclose(p[:, 3], np.abs(p[:, :3]) @ [0.05, 0.04, 0.02])  # offsets: the half extents
    assert (box.vertices @ p[:, :3].T - p[:, 3]).max() < 1e-12  # every vertex inside every plane
    inward = convex_planes(box.vertices, box.faces[:, ::-1])  # inward-facing triangles: the same outward planes
    assert np.allclose(np.sort(inward, 0), np.sort(p, 0))
    assert convex_planes(box.vertices, box.faces[:-1]) is None  # one triangle missing: not closed
    ell = trimesh.util.concatenate([box, trimesh.creation.box(extents=(0.1, 0.08, 0.04),
                                                               transform=trimesh.transformations.translation_matrix(
                                                                   (0.1, 0.04, 0.0)))])
    assert convex_planes(ell.vertices, ell.faces) is None  # two boxes: each edge twice each way is refused too
    notch = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    v = notch.vertices.copy()
    v[np.argmax(v.sum(1))] *= 0.5  # one corner pushed in: a dent, not convex
    assert convex_planes(v, notch.faces) is None


def test_the_convex_path_is_the_float64_triangle_hit(prism):
    """On every pixel of a row through the prism (and a sample of the image), the depth is the float64
    Moeller-Trumbore hit of the pixel's float32 ray to 2e-7 m; where that ray hits nothing, the table's depth."""
    cfg = paper()
    r = prism.renderer("convex")
    assert r._planes is not None and r._planes.shape == (6, 4)
    v, f = prism.object_vertices_world(), np.asarray(prism.mesh.faces)
    rng = np.random.default_rng(3)
    n_hits = 0
    for vp in (Viewpoint(0.0, 0.0), Viewpoint(120.0, 45.0), Viewpoint(250.0, 75.0)):
        T = camera_pose(vp)
        depth = r.render(T)
        table = prism.renderer("open3d").render(T)
        R, o = np.asarray(T[:3, :3], np.float32), np.asarray(T[:3, 3], np.float32)
        rows = np.nonzero(np.isfinite(depth).any(1))[0]
        pix = [(int(rows[len(rows) // 2]), c) for c in range(cfg.camera.width)]
        pix += [(int(a), int(b)) for a, b in zip(rng.integers(0, cfg.camera.height, 300),
                                                 rng.integers(0, cfg.camera.width, 300))]
        for row, col in pix:
            x, y = r._xs[col], r._ys[row]
            d = np.array([(R[k, 0] * x + R[k, 1] * y) + R[k, 2] for k in range(3)], np.float32).astype(float)
            t = _moeller(o.astype(float), d, v, f)
            if np.isfinite(t) and cfg.camera.near <= t <= cfg.camera.far:
                assert depth[row, col] == pytest.approx(t, abs=2e-7), (vp, row, col)
                n_hits += 1
            elif np.isfinite(table[row, col]) and not np.isfinite(t):  # the table (Embree agrees there)
                assert depth[row, col] == pytest.approx(table[row, col], abs=1e-6), (vp, row, col)
    assert n_hits > 200


def test_the_convex_path_agrees_with_embree(prism):
    """The same pixels hit (up to a few at silhouette edges), depths within 0.05 mm (Embree's float32 triangle
    test is off by up to about 5 um on faces); most pixels differ (other bits), so it is not the default."""
    conv, emb = prism.renderer("convex"), prism.renderer("open3d")
    differ = 0
    for vp in VIEWS:
        T = camera_pose(vp)
        a, b = conv.render(T), emb.render(T)
        assert (np.isfinite(a) != np.isfinite(b)).sum() <= 3, vp
        both = np.isfinite(a) & np.isfinite(b)
        dev = np.abs(a[both] - b[both])
        assert np.quantile(dev, 0.999) < 5e-5, vp
        differ += int((dev > 0).sum())
    assert differ > 1000


def test_views_without_a_convex_mesh_or_with_the_table_too_near_are_embree_bit_for_bit(ycb_root, monkeypatch):
    with Scene("006_mustard_bottle", yaw_deg=70.0, ycb_root=ycb_root) as s:
        conv, emb = s.renderer("convex"), s.renderer("open3d")
        assert conv._planes is None
        for vp in VIEWS[:4]:
            T = camera_pose(vp)
            assert conv.render(T).tobytes() == emb.render(T).tobytes()
    with Scene("prism_10x8x4", yaw_deg=30.0) as s:
        T = camera_pose(Viewpoint(40.0, 30.0))
        conv = s.renderer("convex")
        monkeypatch.setattr(conv, "_dmax", 1e3)  # as if the table were nearer than `near`: Embree casts the rays
        assert conv.render(T).tobytes() == s.renderer("open3d").render(T).tobytes()


def test_unknown_renderer_names_the_three(prism):
    with pytest.raises(ValueError, match="'open3d'.*'convex'.*'pybullet'"):
        prism.renderer("embree")


def test_the_generator_gives_the_same_labels_with_either_renderer():
    """One seeded training pose: labels, steps and paths are those of the Embree renderer (the states differ in
    their last bits). benchmarks/ssl_generator.py --renderer convex checks the 20 default poses."""
    from avlib.learning import selfsup
    from avlib.study.dispatch import drop_pose_scene

    task = selfsup.make_ssl_tasks(("prism_10x8x4",), 2)[1]
    params = selfsup.GenParams(tree="d1", rounds=1)
    cfg = paper()
    rows = {}
    for name in ("open3d", "convex"):
        drop_pose_scene()
        c = cfg.with_(sim=dataclasses.replace(cfg.sim, renderer=name))
        rows[name] = selfsup.generate_task(task, config=c, params=params)["rows"]
    drop_pose_scene()
    key = ("home_node", "label", "steps", "path_dirs")
    assert len(rows["open3d"]) >= 3
    assert [[r[k] for k in key] for r in rows["convex"]] == [[r[k] for k in key] for r in rows["open3d"]]
    assert any(not np.array_equal(a["state"], b["state"]) for a, b in zip(rows["convex"], rows["open3d"]))
