"""The renderer "convex": a closed convex mesh (the training prisms) hit where its face planes say, not through
Embree. Checked against an independent float64 ray-triangle test, against Embree, on other meshes and with a table
nearer than `near`; the generator's labels with it: tests/test_ssl_committed.py."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

import avlib.sim.scene as scene_mod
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
    assert convex_planes(ell.vertices, ell.faces) is None  # two boxes side by side: vertices outside face planes
    card = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]])  # a two-sided square: closed, but no volume
    assert convex_planes(np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0.0]]), card) is None
    notch = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    v = notch.vertices.copy()
    v[np.argmax(v.sum(1))] *= 0.5  # one corner pushed in: a dent, not convex
    assert convex_planes(v, notch.faces) is None


def _table_raw(o: np.ndarray, d: np.ndarray, box) -> float:
    """The table box's unclipped hit distance of one float32 ray (the renderer's numpy ray-box), inf on a miss."""
    return float(scene_mod._ray_box_top_first(o, [np.array([d[0]]), np.array([d[1]]), np.array([d[2]])], *box)[0])


def test_the_convex_path_is_the_float64_triangle_hit(prism, monkeypatch):
    """Nothing is cast through Embree, and on every pixel of a row through the prism (and a sample of the image)
    the depth is the nearer of the float64 Moeller-Trumbore hit of the pixel's float32 ray and the table's hit, to
    2e-7 m (Embree's depths are off by more at some of these pixels), NaN where that lies outside [near, far]."""
    cfg = paper()
    r = prism.renderer("convex")
    assert r._planes is not None and r._planes.shape == (6, 4)

    def no_cast(rays):
        raise AssertionError("the convex path cast rays through Embree")

    monkeypatch.setattr(r, "_cast_rays", no_cast)
    v, f = prism.object_vertices_world(), np.asarray(prism.mesh.faces)
    rng = np.random.default_rng(3)
    n_hits = 0
    for vp in (Viewpoint(0.0, 0.0), Viewpoint(120.0, 45.0), Viewpoint(250.0, 75.0), Viewpoint(60.0, 85.0)):
        T = camera_pose(vp)
        depth = r.render(T)
        R, o = np.asarray(T[:3, :3], np.float32), np.asarray(T[:3, 3], np.float32)
        rows = np.nonzero(np.isfinite(depth).any(1))[0]
        pix = [(int(rows[len(rows) // 2]), c) for c in range(cfg.camera.width)]
        pix += [(int(a), int(b)) for a, b in zip(rng.integers(0, cfg.camera.height, 300),
                                                 rng.integers(0, cfg.camera.width, 300))]
        for row, col in pix:
            x, y = r._xs[col], r._ys[row]
            d = np.array([(R[k, 0] * x + R[k, 1] * y) + R[k, 2] for k in range(3)], np.float32)
            t_obj = _moeller(o.astype(float), d.astype(float), v, f)
            t = min(t_obj, _table_raw(o, d, r.box))
            if cfg.camera.near <= t <= cfg.camera.far:
                assert depth[row, col] == pytest.approx(t, abs=2e-7), (vp, row, col)
                n_hits += t == t_obj
            else:
                assert np.isnan(depth[row, col]), (vp, row, col)
    assert n_hits > 300


def test_the_convex_path_agrees_with_embree(prism):
    """The same pixels hit (up to a few at silhouette edges), 99.9 % of the depths within 0.05 mm (Embree's
    float32 triangle test is off by up to about 1.6e-5 m); most pixels differ (other bits), so it is not the
    default."""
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


def test_views_without_a_convex_mesh_are_embree_bit_for_bit(ycb_root):
    with Scene("006_mustard_bottle", yaw_deg=70.0, ycb_root=ycb_root) as s:
        conv, emb = s.renderer("convex"), s.renderer("open3d")
        assert conv._planes is None
        for vp in VIEWS[:4]:
            T = camera_pose(vp)
            assert conv.render(T).tobytes() == emb.render(T).tobytes()


def test_a_table_nearer_than_near_still_hides_the_prism(prism, monkeypatch):
    """A camera beside the table, 3 cm below its top, looking at the prism: every ray towards it enters the table's
    side face about 5 cm away, nearer than `near`, so Embree returns NaN everywhere (nothing else is in view; the
    prism's top is 7 mm below the line of sight over the table's edge). The convex path, compiled and in numpy,
    compares with the table's unclipped hits and agrees; comparing with the clipped depth would show the prism
    through the table."""
    lo, hi = (np.asarray(b, float) for b in prism.renderer("open3d").box)
    o = np.array([hi[0] + 0.05, 0.5 * (lo[1] + hi[1]), hi[2] - 0.03])
    z = prism.object_vertices_world().mean(0) - o
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], 1)
    T[:3, 3] = o
    conv, emb = prism.renderer("convex"), prism.renderer("open3d")
    a, b = conv.render(T), emb.render(T)
    assert np.isnan(b).all() and np.isnan(a).all()
    with monkeypatch.context() as m:  # the numpy path (as without numba) too
        m.setattr(scene_mod, "convex_merge", None)
        m.setattr(scene_mod, "table_depth", None)
        assert np.isnan(conv.render(T)).all()
        m.setattr(conv, "_dmax", 0.0)
        assert np.isfinite(conv.render(T)).sum() > 1000
    monkeypatch.setattr(conv, "_dmax", 0.0)  # skip the unclipped table: the prism shows through it
    assert np.isfinite(conv.render(T)).sum() > 1000


def test_unknown_renderer_names_the_three(prism):
    with pytest.raises(ValueError, match="'open3d'.*'convex'.*'pybullet'"):
        prism.renderer("embree")
