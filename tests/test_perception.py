"""Perception: clouds, voxel grid, table/object segmentation, unexplored lattice and fused state."""
from dataclasses import replace

import numpy as np
import pytest

from avlib.config import paper
from avlib.geometry import Viewpoint, camera_pose, invert, move, transform_points
from avlib.perception.capture import capture
from avlib.perception.cloud import (
    EmptyDepthError,
    NoObjectError,
    PerceptionError,
    View,
    VoxelSums,
    depth_to_world,
    fit_table_plane,
    merge_voxel_sums,
    observe,
    voxel_downsample,
    voxel_sums,
)
from avlib.perception.state import EnvironmentState, image_pixels, keep_mask
from avlib.sim.scene import Open3DRenderer, Scene

START = Viewpoint(180.0, 180.0 / 7.0)
ALL_AROUND = [START] + [Viewpoint(a, 45.0) for a in range(0, 360, 45)] + [Viewpoint(0.0, 0.0)]
PRISMS = [("prism_6x6x6", 0, (0.06, 0.06, 0.06)), ("prism_10x8x4", 0, (0.10, 0.08, 0.04)),
          ("prism_10x8x4", 1, (0.10, 0.08, 0.04)), ("prism_20x6x5", 0, (0.20, 0.06, 0.05)),
          ("prism_20x6x5", 1, (0.20, 0.06, 0.05)), ("prism_20x6x5", 2, (0.20, 0.06, 0.05))]


def box_sdf(p: np.ndarray, size) -> np.ndarray:
    """Signed distance (m) of mesh-frame points to a centred box (negative inside)."""
    q = np.abs(p) - np.asarray(size) / 2
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


@pytest.fixture(scope="module", params=PRISMS, ids=[f"{o}-pose{k}" for o, k, _ in PRISMS])
def prism_capture(request):
    oid, k, size = request.param
    with Scene(oid, yaw_deg=30.0, pose_index=k) as scene:
        cap = capture(scene, ALL_AROUND)
        yield scene, cap, size


def test_fused_prism_has_the_prism_dimensions(prism_capture):
    scene, cap, size = prism_capture
    pts = transform_points(invert(scene.object_pose), cap.state.object_points)
    extent = pts.max(0) - pts.min(0)
    assert np.all(np.abs(extent - np.asarray(size)) <= 0.01), (extent, size)
    assert np.mean(np.abs(box_sdf(pts, size)) <= 0.005) >= 0.95


def test_points_inside_the_solid_stay_unexplored(prism_capture):
    """Lattice points >= 6 mm inside the prism (beyond the 1 % depth tolerance at 0.4-0.6 m) are never
    removed, whatever the views (including the top of the 20 cm prism, outside the start view's image)."""
    scene, cap, size = prism_capture
    lat = cap.states[0].lattice
    pts = lat.all_points()
    inside = pts[box_sdf(transform_points(invert(scene.object_pose), pts), size) < -0.006]
    assert len(inside) > 50
    for state in cap.states:
        unexp = {tuple(p) for p in np.round(state.unexplored_points, 6)}
        missing = [p for p in np.round(inside, 6) if tuple(p) not in unexp]
        assert not missing, f"{len(missing)} interior points left the unexplored set"


def test_original_first_view_rule_loses_the_top_of_tall_objects():
    """With the original rule (no column margin) the part of a 20 cm prism outside the start view's image
    leaves the unexplored set: the reason for first_view_column_margin."""
    cfg = paper()
    cfg = cfg.with_(perception=replace(cfg.perception, first_view_column_margin=None))
    size = (0.20, 0.06, 0.05)
    with Scene("prism_20x6x5", yaw_deg=30.0, pose_index=2, config=cfg) as scene:
        cap = capture(scene, ALL_AROUND[:1], config=cfg)
    pts = cap.state.lattice.all_points()
    inside = pts[box_sdf(transform_points(invert(scene.object_pose), pts), size) < -0.006]
    unexp = {tuple(p) for p in np.round(cap.state.unexplored_points, 6)}
    lost = [p for p in np.round(inside, 6) if tuple(p) not in unexp]
    assert lost and min(p[2] for p in lost) > scene.object_vertices_world()[:, 2].max() - 0.05


def test_inside_points_all_kept_when_first_view_does_not_bound(tmp_path):
    cfg = paper()
    cfg = cfg.with_(perception=replace(cfg.perception, first_view_bounds=False))
    size = (0.20, 0.06, 0.05)
    with Scene("prism_20x6x5", yaw_deg=30.0, pose_index=2, config=cfg) as scene:  # stands 20 cm tall
        cap = capture(scene, ALL_AROUND[:4], config=cfg)
    pts = cap.state.lattice.all_points()
    inside = pts[box_sdf(transform_points(invert(scene.object_pose), pts), size) < -0.006]
    unexp = {tuple(p) for p in np.round(cap.state.unexplored_points, 6)}
    assert len(inside) > 500 and all(tuple(p) in unexp for p in np.round(inside, 6))


def test_seen_free_space_is_removed(prism_capture):
    scene, cap, size = prism_capture
    st0 = cap.states[0]
    top = scene.object_vertices_world()[:, 2].max()
    # the start view looks down on the object: nothing above its top (beyond the kept column of 3 cm over
    # the footprint, see first_view_column_height) can be hidden from it
    assert not np.any(st0.unexplored_points[:, 2] > top + scene.config.perception.first_view_column_height + 0.01)
    # after views all around, no unexplored point that some view had inside its image lies 2 cm away from the
    # prism and 2 cm above the table (points no image holds stay: a view says nothing about them; the first
    # view's column keeps a few above the 20 cm prism's back, outside every image of this set)
    st = cap.state
    U = st.unexplored_points
    seen = np.zeros(len(U), bool)
    for v in st.views:
        seen |= image_pixels(U, v.camera_pose, st.config.camera)[3]
    d = box_sdf(transform_points(invert(scene.object_pose), U), size)
    assert seen.sum() > 0.9 * len(U)  # nearly every point left was inside some image: the check has teeth
    assert not np.any(seen & (d > 0.02) & (U[:, 2] > st.table_height + 0.02))
    # the layers below the table top are never removed
    lat = st.lattice
    below = lat.all_points()
    below = below[below[:, 2] < lat.table_z]
    assert len(below) > 0 and np.all(np.isin(np.round(below, 6).view([("", float)] * 3),
                                             np.round(st.unexplored_points, 6).view([("", float)] * 3)))


def test_unexplored_never_grows(prism_capture):
    _, cap, _ = prism_capture
    for a, b in zip(cap.states, cap.states[1:]):
        assert not np.any(b.unexplored_mask & ~a.unexplored_mask)
        assert len(b.object_points) >= len(a.object_points)


def test_view_order_does_not_change_the_state():
    with Scene("prism_10x8x4", yaw_deg=75.0) as scene:
        views = {}
        for vp in [START, move(START, "NE"), move(START, "W"), Viewpoint(0, 45)]:
            depth, T = scene.render(vp)
            views[vp] = observe(depth, T, vp)
    a, b, c, d = views.values()
    s1 = EnvironmentState.start(a).add(b).add(c).add(d)
    s2 = EnvironmentState.start(a).add(d).add(c).add(b)
    s3 = EnvironmentState.start(a).add(c).add(b).add(d).add(b)  # repeated views change nothing
    assert s1.same_as(s2) and s1.same_as(s3)
    assert s1.viewpoints == s2.viewpoints
    assert not s1.same_as(EnvironmentState.start(a).add(b))


def test_voxel_grid_is_pcl_style():
    leaf = 0.01
    pts = np.array([[0.001, 0.001, 0.001], [0.009, 0.009, 0.009], [0.011, 0.0, 0.0], [-0.001, 0.0, 0.0]])
    out = voxel_downsample(pts, leaf)
    expected = np.array([[-0.001, 0.0, 0.0], [0.005, 0.005, 0.005], [0.011, 0.0, 0.0]])
    assert np.allclose(np.sort(out, axis=0), np.sort(expected, axis=0))
    rng = np.random.default_rng(1)
    cloud = rng.uniform(-0.1, 0.1, (5000, 3))
    parts = [voxel_sums(cloud[:2000], leaf), voxel_sums(cloud[2000:], leaf)]
    merged = merge_voxel_sums(parts)
    assert np.allclose(merged.centroids, voxel_sums(cloud, leaf).centroids)  # union voxelised once
    assert len(VoxelSums.empty().centroids) == 0


@pytest.mark.parametrize("compiled", [True, False])
def test_rectangle_inside_hull_is_shown_only_where_the_hull_holds_it(compiled, monkeypatch):
    from scipy.spatial import ConvexHull

    from avlib.perception import kernels
    from avlib.perception.cloud import _rectangle_inside_hull

    if not compiled:
        monkeypatch.setattr(kernels, "rectangle_inside_support", None)
    elif kernels.rectangle_inside_support is None:
        pytest.skip("compiled kernels disabled")
    rng = np.random.default_rng(2)
    shown = 0
    for _ in range(2000):
        xy = rng.uniform(-1, 1, (int(rng.integers(3, 300)), 2)) * rng.uniform(0.1, 2, 2)
        lo = rng.uniform(-1, 0.5, 2)
        hi = lo + rng.uniform(0, 0.8, 2)
        if _rectangle_inside_hull(xy, lo, hi):
            shown += 1
            eq = ConvexHull(xy).equations
            corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
            assert (corners @ eq[:, :2].T + eq[:, 2] < -1e-8).all()  # inside, by more than rounding
    assert shown > 500
    # a table seen around an object: its bounding rectangle lies inside
    table = rng.uniform([0.2, -0.3], [0.7, 0.3], (4000, 2))
    assert _rectangle_inside_hull(table, np.array([0.4, -0.05]), np.array([0.5, 0.05]))
    assert not _rectangle_inside_hull(table, np.array([0.4, -0.05]), np.array([0.75, 0.05]))  # beyond the table
    assert not _rectangle_inside_hull(table[:2], np.array([0.4, -0.05]), np.array([0.5, 0.05]))


@pytest.mark.parametrize("method", ["histogram", "ransac"])
def test_table_plane_found(method):
    cfg = replace(paper().perception, table_method=method)
    rng = np.random.default_rng(3)
    table = np.column_stack([rng.uniform(0.3, 0.6, 20000), rng.uniform(-0.2, 0.2, 20000),
                             0.125 + 0.0005 * rng.standard_normal(20000)])
    box = rng.uniform([0.42, -0.03, 0.125], [0.48, 0.03, 0.185], (4000, 3))
    plane = fit_table_plane(np.vstack([table, box]), 0.125, cfg)
    assert plane.z0 == pytest.approx(0.125, abs=0.0005) and plane.tilt_deg < 0.5
    with pytest.raises(PerceptionError, match="no table plane"):
        fit_table_plane(box + [0, 0, 0.1], 0.125, cfg)


def test_empty_depth_and_no_object_errors():
    cfg = paper()
    T = camera_pose(START)
    with pytest.raises(EmptyDepthError, match="no valid pixel"):
        observe(np.full((480, 640), np.nan, np.float32), T, START)
    with Scene("prism_6x6x6") as scene:
        table_only = Open3DRenderer([scene.table_mesh_world()], cfg.camera)
        view = observe(table_only.render(T), T, START)
    assert view.n_object_points == 0
    with pytest.raises(NoObjectError, match="sees no object points"):
        EnvironmentState.start(view)


def test_depth_to_world_inverts_projection():
    cfg = paper()
    T = camera_pose(Viewpoint(123, 37))
    depth = np.full((480, 640), np.nan, np.float32)
    depth[100, 200] = 0.5
    p = depth_to_world(depth, T, cfg.camera)
    assert p.shape == (1, 3)
    pc = transform_points(invert(T), p)[0]
    assert cfg.camera.fx * pc[0] / pc[2] + cfg.camera.cx == pytest.approx(200, abs=1e-6)
    assert cfg.camera.fy * pc[1] / pc[2] + cfg.camera.cy == pytest.approx(100, abs=1e-6)
    assert pc[2] == pytest.approx(0.5, abs=1e-6)
    with pytest.raises(ValueError, match="480x640"):
        depth_to_world(np.zeros((10, 10)), T, cfg.camera)


def test_keep_mask_rules():
    """Hand-made depth: a wall at 0.5 m. Points in front are free, behind it hidden, below the table kept."""
    cfg = paper()
    T = np.eye(4)
    depth = np.full((480, 640), 0.5, np.float32)
    view = View(START, T, depth, None, VoxelSums.empty(), 0)
    pts = np.array([[0, 0, 0.3], [0, 0, 0.7], [0, 0, 0.5], [10.0, 0, 0.7], [0, 0, -1.0]])
    table_z = -10.0
    m = keep_mask(pts, view, table_z, cfg.camera)
    assert m.tolist() == [False, True, False, False, False]
    m2 = keep_mask(pts, view, table_z, cfg.camera, keep_outside=True)
    assert m2.tolist() == [False, True, False, True, True]  # outside the image / behind: not seen, kept
    m3 = keep_mask(pts, view, 0.6, cfg.camera)
    assert m3.tolist() == [True, True, True, False, True]


def test_view_filled_by_a_large_object_uses_the_start_views_table():
    """Close to the 43.5 cm cinder block's end the image holds no table: with the start view's plane as a
    hint the view is still usable; without it the error says what is wrong."""
    from avlib.episode.engine import ViewCache

    with Scene("cinder_block", yaw_deg=0.0) as scene:
        vp = Viewpoint(0, 45)
        depth, T = scene.render(vp)
        with pytest.raises(PerceptionError, match="no table plane"):
            observe(depth, T, vp)
        cache = ViewCache(scene)
        base = cache.start_state(START)
        st = cache.add(base, vp)
        assert st.views[0].plane.n_inliers == 0 or st.views[1].plane.n_inliers == 0
        assert len(st.object_points) > len(base.object_points)


def test_column_mask_sweeps_the_footprint_away_from_the_camera():
    """A 2 x 2 cm footprint at the origin seen from x = -1 m, swept 10 cm: points behind it (up to 10 cm) are in
    the column, points in front of it, beside it or beyond the sweep are not; no sweep = the footprint alone."""
    from avlib.perception.state import column_mask

    lo, hi, cam = np.array([-0.01, -0.01]), np.array([0.01, 0.01]), np.array([-1.0, 0.0])
    xy = np.array([[0.0, 0.0], [0.05, 0.0], [0.109, 0.009], [0.12, 0.0], [-0.02, 0.0], [0.05, 0.02]])  # m
    assert column_mask(xy, lo, hi, cam, 0.10).tolist() == [True, True, True, False, False, False]
    assert column_mask(xy, lo, hi, cam, 0.0).tolist() == [True, False, False, False, False, False]
    # a diagonal camera sweeps diagonally
    diag = column_mask(np.array([[0.05, 0.05], [0.05, -0.05]]), lo, hi, np.array([-1.0, -1.0]), 0.10)
    assert diag.tolist() == [True, False]
    # a camera on the other side sweeps the other way; the boundary is inclusive
    assert column_mask(np.array([[-0.05, 0.0], [0.05, 0.0], [-0.11, 0.01]]), lo, hi, np.array([1.0, 0.0]),
                       0.10).tolist() == [True, False, True]
    # a camera above the footprint's centre (here 0.5 mm off it) has no direction and sweeps nowhere
    assert column_mask(xy, lo, hi, np.array([5e-4, 0.0]), 0.10).tolist() == [True, False, False, False, False, False]


def test_first_view_keeps_the_hidden_back_of_a_deep_box(ycb_root, monkeypatch):
    """003_cracker_box at yaw 90 shows the start view its 6 cm face; its 16 cm depth runs away from the camera
    and the back of its top leaves the start image. With the column swept 10 cm no lattice point deeper than 6 mm
    inside the box is declared free; with the footprint column alone (the previous rule) hundreds are."""
    from avlib.grasp.truth import signed_distance

    monkeypatch.setenv("AVLIB_YCB_ROOT", str(ycb_root))
    lost = {}
    for depth in (0.10, None):
        cfg = paper()
        cfg = cfg.with_(perception=replace(cfg.perception, first_view_column_depth=depth))
        with Scene("003_cracker_box", yaw_deg=90.0, config=cfg) as scene:
            st = capture(scene, [START], config=cfg).state
            pts = st.lattice.all_points()
            inside = pts[signed_distance(scene.mesh.vertices, scene.mesh.faces, scene.object_pose, pts) < -0.006]
        unexp = {tuple(p) for p in np.round(st.unexplored_points, 6)}
        lost[depth] = sum(tuple(p) not in unexp for p in np.round(inside, 6))
    assert lost[0.10] == 0
    assert lost[None] > 100


# ---- the table plane's least-squares fit (cloud.fit_plane) ---------------------------------------------------
def _tilted_table(rng, n, noise):
    a, b, c = rng.normal(0, 2e-3), rng.normal(0, 2e-3), 0.7 + rng.normal(0, 0.01)
    x, y = rng.uniform(0.2, 0.8, n), rng.uniform(-0.3, 0.3, n)
    return np.column_stack([x, y, c + a * x + b * y + rng.normal(0, noise, n)]), (a, b, c)


def _plane_paths():
    import avlib.perception.kernels as pk

    return ["compiled", "numpy"] if pk.plane_fit is not None else ["numpy"]


@pytest.mark.parametrize("path", _plane_paths())
def test_plane_fit_agrees_with_lstsq_and_recovers_the_plane(monkeypatch, path):
    """On tables of 50-20 000 points the normal equations (not lstsq: it is made to fail) give lstsq's plane to
    1e-12 with noise, and the true plane to 1e-12 without; on both paths (compiled, numpy's sums)."""
    import avlib.perception.cloud as cloud
    import avlib.perception.kernels as pk

    lstsq = cloud._fit_plane_lstsq
    if path == "numpy":
        monkeypatch.setattr(pk, "plane_fit", None)

    def no_lstsq(pts):
        raise AssertionError("fit_plane fell back to lstsq on a well-posed table")

    monkeypatch.setattr(cloud, "_fit_plane_lstsq", no_lstsq)
    rng = np.random.default_rng(11)
    for n in (50, 400, 3000, 20000):
        pts, _ = _tilted_table(rng, n, 1e-3)
        assert np.abs(np.subtract(cloud.fit_plane(pts), lstsq(pts))).max() < 1e-12
        exact, truth = _tilted_table(rng, n, 0.0)
        assert np.abs(np.subtract(cloud.fit_plane(exact), truth)).max() < 1e-12


def test_plane_fit_paths_agree_to_1e_15():
    import avlib.perception.cloud as cloud
    import avlib.perception.kernels as pk

    if pk.plane_fit is None:
        pytest.skip("no compiled kernels (numba missing or AVLIB_NUMBA=0): one path only")
    pts, _ = _tilted_table(np.random.default_rng(12), 5000, 1e-3)
    compiled = cloud.fit_plane(pts)
    kernel, pk.plane_fit = pk.plane_fit, None
    try:
        numpy_sums = cloud.fit_plane(pts)
    finally:
        pk.plane_fit = kernel
    assert np.abs(np.subtract(numpy_sums, compiled)).max() < 1e-15


def _ill_posed(rng, kind):
    t = rng.uniform(0.2, 0.8, 300)
    if kind == "line":  # x, y on one line: no unique plane
        return np.column_stack([t, 0.5 * t - 0.1, 0.7 + 1e-3 * t])
    if kind == "near_line":  # 1e-9 m off the line: collinear to rounding
        return np.column_stack([t, 0.5 * t - 0.1 + 1e-9 * rng.normal(size=300), 0.7 + 1e-3 * t])
    z = 0.7 + 1e-3 * rng.normal(size=300)
    if kind == "x_constant":  # 0.3 is not exact in binary: centring leaves the same rounding on every point
        return np.column_stack([np.full(300, 0.3), t - 0.5, z])
    return np.column_stack([t, np.full(300, 0.1), z])  # y constant


@pytest.mark.parametrize("path", _plane_paths())
@pytest.mark.parametrize("kind", ["line", "near_line", "x_constant", "y_constant"])
def test_ill_posed_planes_take_lstsq_without_warnings(monkeypatch, path, kind):
    """No unique plane (x, y collinear, or one of them constant): both paths give lstsq's minimum-norm answer
    exactly, which still fits the points, and no floating-point warning escapes."""
    import warnings

    import avlib.perception.cloud as cloud
    import avlib.perception.kernels as pk

    if path == "numpy":
        monkeypatch.setattr(pk, "plane_fit", None)
    pts = _ill_posed(np.random.default_rng(13), kind)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = cloud.fit_plane(pts)
    assert got == cloud._fit_plane_lstsq(pts)
    resid = pts[:, 2] - (got[0] * pts[:, 0] + got[1] * pts[:, 1] + got[2])
    assert np.abs(resid).max() < (1e-8 if kind in ("line", "near_line") else 5e-3)
