"""Scene construction, settling and the two depth renderers."""
import math

import numpy as np
import pytest

from avlib.config import paper
from avlib.geometry import Viewpoint, camera_pose
from avlib.perception.cloud import depth_to_world
from avlib.sim.scene import Scene, opengl_projection


@pytest.fixture(scope="module")
def prism_scene():
    with Scene("prism_10x8x4", yaw_deg=30.0, pose_index=0) as s:
        yield s


def test_prism_settles_on_table_with_requested_pose(prism_scene):
    s = prism_scene
    v = s.object_vertices_world()
    tz = paper().table.centre[2]
    assert v[:, 2].min() == pytest.approx(tz, abs=0.002)
    # pose 0 of the 10x8x4 prism is roll 90 deg: the 8 cm side stands vertical
    assert v[:, 2].max() - v[:, 2].min() == pytest.approx(0.08, abs=0.002)
    # the 10 cm side keeps the requested yaw of 30 deg about z
    x_axis = s.object_pose[:3, 0]
    assert math.degrees(math.atan2(x_axis[1], x_axis[0])) == pytest.approx(30.0, abs=1.0)
    assert np.allclose(s.object_pose[:3, :3].T @ s.object_pose[:3, :3], np.eye(3), atol=1e-9)


def test_object_pose_is_exact_for_rendering(prism_scene):
    """A top view sees the prism's top face at the depth its pose predicts."""
    s = prism_scene
    vp = Viewpoint(0.0, 0.0)
    depth, T = s.render(vp)
    top = s.object_vertices_world()[:, 2].max()
    cam_z = T[2, 3]
    centre_px = depth[240, 320]  # the ray through (320, 240) passes ~1 mm from the table centre
    assert centre_px == pytest.approx(cam_z - top, abs=5e-4)


def test_renderers_agree_on_object_pixels(prism_scene):
    s = prism_scene
    cfg = s.config
    for vp in (Viewpoint(180, 45), Viewpoint(60, 70)):
        a, T = s.render(vp, "open3d")
        b, _ = s.render(vp, "pybullet")
        both = np.isfinite(a) & np.isfinite(b)
        pts = depth_to_world(np.where(both, a, np.nan), T, cfg.camera)
        obj = pts[:, 2] > cfg.table.centre[2] + 0.003
        diffs = np.abs(a[both] - b[both])[obj]
        assert obj.sum() > 2000
        assert np.median(diffs) <= 0.001
        assert np.mean(np.isfinite(a) != np.isfinite(b)) < 0.01


def test_ycb_renderers_agree(ycb_root):
    with Scene("006_mustard_bottle", yaw_deg=45.0, ycb_root=ycb_root) as s:
        a, T = s.render(Viewpoint(200, 40), "open3d")
        b, _ = s.render(Viewpoint(200, 40), "pybullet")
        both = np.isfinite(a) & np.isfinite(b)
        pts = depth_to_world(np.where(both, a, np.nan), T, s.config.camera)
        obj = pts[:, 2] > s.config.table.centre[2] + 0.003
        assert obj.sum() > 2000
        assert np.median(np.abs(a[both] - b[both])[obj]) <= 0.001


def test_depth_range_is_clipped(prism_scene):
    depth, _ = prism_scene.render(Viewpoint(180, 85))
    valid = depth[np.isfinite(depth)]
    assert valid.min() >= 0.10 and valid.max() <= 3.0
    assert np.isnan(depth).any()  # beyond the table edge nothing returns


def test_projection_matrix_maps_principal_point_to_pixel_centre():
    cam = paper().camera
    P = opengl_projection(cam, 0.1, 3.0)
    # a point on the optical axis (eye frame looks along -z) lands on pixel (cx, cy)
    clip = P @ np.array([0.0, 0.0, -1.0, 1.0])
    ndc = clip[:3] / clip[3]
    u = (ndc[0] + 1) / 2 * cam.width - 0.5
    v = (1 - ndc[1]) / 2 * cam.height - 0.5
    assert (u, v) == pytest.approx((cam.cx, cam.cy), abs=1e-9)


def test_invalid_viewpoint_rejected(prism_scene):
    from avlib.geometry import InvalidViewpointError

    with pytest.raises(InvalidViewpointError, match="<= 85"):
        prism_scene.render(Viewpoint(0, 90))


def test_every_procedural_object_settles():
    from avlib.sim.objects import procedural_ids

    for oid in procedural_ids():
        from avlib.sim.objects import get_object

        for k in range(len(get_object(oid).poses)):
            with Scene(oid, yaw_deg=10.0, pose_index=k) as s:
                v = s.object_vertices_world()
                assert v[:, 2].min() == pytest.approx(s.table_centre[2], abs=0.003), (oid, k)


def test_fast_open3d_path_equals_casting_every_ray(prism_scene):
    r = prism_scene.renderer("open3d")
    for vp in (Viewpoint(180, 45), Viewpoint(0, 0), Viewpoint(33, 85), Viewpoint(270, 60), Viewpoint(95, 12)):
        T = camera_pose(vp)
        fast, full = r.render(T), r.render_full(T)
        assert np.array_equal(np.isfinite(fast), np.isfinite(full))
        assert np.nanmax(np.abs(fast - full)) < 1e-6


def test_fast_open3d_path_equals_casting_every_ray_on_a_winged_mesh(ycb_root):
    # the toy airplane's wings leave much of its bounding rectangle empty: the hull-span path skips those rays
    with Scene("072-a_toy_airplane", yaw_deg=37.0) as s:
        r = s.renderer("open3d")
        for vp in (Viewpoint(0, 45), Viewpoint(120, 20), Viewpoint(250, 70), Viewpoint(300, 85), Viewpoint(10, 0)):
            T = camera_pose(vp)
            fast, full = r.render(T), r.render_full(T)
            assert np.array_equal(np.isfinite(fast), np.isfinite(full)), vp
            assert np.nanmax(np.abs(fast - full)) < 1e-6, vp


def test_noise_models_corrupt_depth_reproducibly():
    from dataclasses import replace

    cfg = paper()
    noisy_cfg = cfg.with_(noise=replace(cfg.noise, models=("gaussian", "grazing"), gaussian_percent=1.0))
    vp = Viewpoint(150, 60)
    with Scene("prism_10x8x4", yaw_deg=20.0) as clean, Scene("prism_10x8x4", yaw_deg=20.0, config=noisy_cfg) as noisy:
        a, _ = clean.render(vp)
        b, _ = noisy.render(vp)
        b2, _ = noisy.render(vp)
    assert np.array_equal(b, b2, equal_nan=True)  # same scene, same view: same noise
    both = np.isfinite(a) & np.isfinite(b)
    rel = np.abs(b[both] - a[both]) / a[both]
    assert rel.max() <= 0.01 + 1e-6 and rel.mean() > 0.002  # clipped at one sigma = 1 % of depth
    assert np.isnan(b).sum() > np.isnan(a).sum()  # grazing pixels and silhouette edges dropped


def _ray_box_reference(o, dw, lo, hi):
    """The table box's entry depth written plainly: the top face for rays from above, the slab test for the rest."""
    from avlib.sim.scene import _ray_box

    dx, dy, dz = dw
    depth = np.full(dx.shape, np.inf, np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (hi[2] - o[2]) / dz
    x, y = o[0] + t * dx, o[1] + t * dy
    top = (t > 0) & (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) if o[2] > hi[2] else dz != dz
    depth[top] = t[top]
    rest = np.flatnonzero(~top & (dz < 0)) if o[2] > hi[2] else np.arange(len(dx))
    if o[2] > hi[2] and lo[0] <= o[0] <= hi[0] and lo[1] <= o[1] <= hi[1]:
        rest = rest[:0]
    if len(rest):
        depth[rest] = _ray_box(o, np.stack([dx[rest], dy[rest], dz[rest]], axis=1), lo, hi)
    return depth


def test_table_box_depth_is_the_plain_ray_box_entry_bit_for_bit():
    from avlib.sim.scene import _ray_box_top_first

    rng = np.random.default_rng(5)
    lo, hi = np.array([0.25, -0.3, -0.075], np.float32), np.array([0.65, 0.3, 0.125], np.float32)
    d = rng.normal(size=(3, 4000)).astype(np.float32)
    d[2, :5] = 0.0  # rays parallel to the top face
    for o in ([0.45, 0.0, 0.5], [0.9, 0.4, 0.3], [0.3, 0.1, 0.126], [0.45, 0.0, -0.2]):  # above / beside / below
        o = np.array(o, np.float32)
        got, want = _ray_box_top_first(o, list(d), lo, hi), _ray_box_reference(o, list(d), lo, hi)
        assert got.dtype == np.float32 and np.array_equal(got, want)
        assert np.isfinite(got).any() and not np.isfinite(got).all()  # both hits and misses were exercised
