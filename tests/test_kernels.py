"""The compiled kernels (avlib.jit, numba) give bit for bit the numpy code's results: depth images, hull pixels,
table bands, object clouds and voxel sums, on rendered views and on edge cases. The table plane's least-squares fit
(`kernels.plane_fit`) is not bit for bit numpy's: tests/test_perception.py checks it against lstsq."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")
if not __import__("avlib.jit").jit.enabled():
    pytest.skip("compiled kernels disabled (AVLIB_NUMBA=0): nothing to compare", allow_module_level=True)

import avlib.perception.cloud as cloud  # noqa: E402
import avlib.perception.kernels as pk  # noqa: E402
import avlib.sim.scene as scene_mod  # noqa: E402
from avlib import jit  # noqa: E402
from avlib.config import paper  # noqa: E402
from avlib.geometry import Viewpoint  # noqa: E402

PERCEPTION_KERNELS = ("heights_table", "indices_above", "world_crop", "plane_band", "abs_band", "z_band", "z_histogram",
                      "voxel_sums_packed", "merge_voxel_sums_packed", "keep_mask", "rectangle_inside_support")


def numpy_path(monkeypatch) -> None:
    """Take the renderer's and perception's kernels away, as without numba (the grid of NearPoints, the proof's
    pair test and the table plane's fit stay: their fallbacks have tests of their own, the plane's in
    tests/test_perception.py, since its two paths agree to 1e-15, not bit for bit)."""
    monkeypatch.setattr(scene_mod, "table_depth", None)
    monkeypatch.setattr(scene_mod, "polygon_pixels", None)
    monkeypatch.setattr(scene_mod, "pixel_rays", None)
    monkeypatch.setattr(scene_mod, "convex_merge", None)
    for name in PERCEPTION_KERNELS:
        monkeypatch.setattr(pk, name, None)


def bits(a: np.ndarray) -> bytes:
    a = np.ascontiguousarray(a)
    return a.dtype.str.encode() + repr(a.shape).encode() + a.tobytes()


def test_kernels_are_compiled_and_avlib_numba_0_disables_them(monkeypatch):
    assert jit.enabled()
    from avlib.grasp import kernels as gk

    assert all(getattr(scene_mod, n) is not None for n in ("table_depth", "polygon_pixels", "pixel_rays",
                                                           "scatter_clipped", "convex_merge"))
    assert all(getattr(pk, n) is not None for n in PERCEPTION_KERNELS + ("grid_build", "near_status"))
    assert all(getattr(gk, n) is not None for n in ("pair_may_exist", "box_neighbours", "hull_links", "scatter_max",
                                                "base_frames", "first_distinct"))
    monkeypatch.setenv(jit.DISABLE_ENV, "0")
    assert not jit.enabled() and jit.njit(lambda x: x) is None


def _views():
    """Viewpoints over the whole valid viewsphere, the pole and the grazing limit included."""
    return [Viewpoint(180.0, 180.0 / 7.0), Viewpoint(0.0, 0.0), Viewpoint(33.0, 85.0)] + [
        Viewpoint(float(a), float(p)) for a in range(0, 360, 45) for p in (10.0, 45.0, 70.0)]


@pytest.fixture(scope="module")
def prism_scene():
    from avlib.sim.scene import Scene

    with Scene("prism_10x8x4", 30.0, config=paper()) as s:
        yield s


def _render_and_observe(scene, vps, cfg):
    out = []
    start = None
    for vp in vps:
        depth, T = scene.render(vp)
        view = cloud.observe(depth, T, vp, cfg, table_hint=start)
        start = start or view.plane
        p, vs = view.plane, view.object_voxels
        out.append((bits(depth), (p.a, p.b, p.c, p.z0, p.n_inliers), bits(vs.keys), bits(vs.sums), bits(vs.counts)))
    return out


def test_rendered_and_perceived_views_are_the_numpy_ones_bit_for_bit(prism_scene, monkeypatch):
    cfg = paper()
    vps = _views()
    compiled = _render_and_observe(prism_scene, vps, cfg)
    numpy_path(monkeypatch)
    prism_scene._renderers.clear()
    reference = _render_and_observe(prism_scene, vps, cfg)
    prism_scene._renderers.clear()
    assert len(compiled) == len(vps)
    for vp, a, b in zip(vps, compiled, reference):
        assert a == b, vp
    assert len({c[0] for c in compiled}) == len(vps)  # the views differ from each other


def test_convex_renderer_views_are_the_numpy_ones_bit_for_bit(monkeypatch):
    """The renderer "convex" (the prism's face planes instead of Embree): kernel and numpy path alike."""
    from avlib.sim.scene import Scene

    cfg = paper()
    cfg = cfg.with_(sim=dataclasses.replace(cfg.sim, renderer="convex"))
    vps = _views() + [Viewpoint(45.0, 85.0), Viewpoint(90.0, 80.0)]  # camera near the table: its unclipped hits
    with Scene("prism_20x6x5", 77.0, pose_index=1, config=cfg) as s:
        compiled = _render_and_observe(s, vps, cfg)
        assert s.renderer()._planes is not None
        numpy_path(monkeypatch)
        s._renderers.clear()
        assert _render_and_observe(s, vps, cfg) == compiled


def test_ycb_views_are_the_numpy_ones_bit_for_bit(ycb_root, monkeypatch):
    """A YCB mesh: a projected hull of many vertices."""
    from avlib.sim.scene import Scene

    cfg = paper()
    vps = _views()[:6]
    with Scene("006_mustard_bottle", 70.0, config=cfg, ycb_root=ycb_root) as s:
        compiled = _render_and_observe(s, vps, cfg)
        numpy_path(monkeypatch)
        s._renderers.clear()
        assert _render_and_observe(s, vps, cfg) == compiled


def _box_renderer():
    """A renderer with the table box only; its mesh list drives the fast path through one tiny triangle."""
    cfg = paper()
    lo, hi = np.array([-0.3, -0.4, 0.6]), np.array([0.5, 0.4, 0.7])
    tri = (np.array([[0.0, 0.0, 0.72], [0.01, 0.0, 0.72], [0.0, 0.01, 0.72]]), np.array([[0, 1, 2]]))
    return scene_mod.Open3DRenderer([tri], cfg.camera, box=(lo, hi)), cfg


@pytest.mark.parametrize("origin, sees_box", [
    ((0.1, 0.0, 1.2), True),    # straight above the box: only the top face can be hit
    ((1.4, 0.3, 0.9), True),    # above the top, beside the box: the side faces too
    ((1.2, -1.1, 0.65), True),  # below the top face: every ray through the slab test
    ((0.0, 0.0, 0.65), False),  # inside the box: every ray starts inside (entry distance 0), no return
])
def test_table_depth_matches_the_numpy_ray_box_on_every_pixel(origin, sees_box):
    rd, cfg = _box_renderer()
    rng = np.random.default_rng(7)
    o = np.asarray(origin)
    looks = [np.array([0.1, 0.0, 0.65]) - o, rng.normal(size=3), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0, 0])]
    n_finite = 0
    for look in looks:
        z = look / np.linalg.norm(look)
        x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([1.0, 0, 0])
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, :3] = np.stack([x, np.cross(z, x), z], 1)
        T[:3, 3] = o
        R, of = np.asarray(T[:3, :3], np.float32), np.asarray(o, np.float32)
        got = scene_mod.table_depth(rd._xs, rd._ys, R, of, *rd.box, np.float32(cfg.camera.near),
                                    np.float32(cfg.camera.far))
        dw = [((R[k, 0] * rd._xs)[None, :] + (R[k, 1] * rd._ys)[:, None] + R[k, 2]).reshape(-1) for k in range(3)]
        want = scene_mod.clip_depth(scene_mod._ray_box_top_first(of, dw, *rd.box), cfg.camera)
        assert got.view(np.uint32).tobytes() == want.view(np.uint32).tobytes()
        n_finite += int(np.isfinite(want).sum())
    assert (n_finite > 0) == sees_box


def test_a_ray_parallel_to_a_face_is_handled_as_numpy_does():
    """dz = 0 (a horizontal ray) divides by zero: inf or NaN, never an exception, and the same answer."""
    rd, cfg = _box_renderer()
    lo, hi = rd.box
    xs, ys = np.array([0.0, 1.0, -1.0], np.float32), np.array([0.0], np.float32)
    for o in (np.array([2.0, 0.0, 0.65], np.float32), np.array([2.0, 0.0, 0.7], np.float32),
              np.array([0.0, 0.0, 0.9], np.float32)):
        R = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], np.float32)  # camera z = world -x, rays horizontal
        got = scene_mod.table_depth(xs, ys, R, o, lo, hi, np.float32(0.01), np.float32(10.0))
        dw = [((R[k, 0] * xs)[None, :] + (R[k, 1] * ys)[:, None] + R[k, 2]).reshape(-1) for k in range(3)]
        with np.errstate(all="ignore"):
            want = scene_mod._ray_box_top_first(o, dw, lo, hi)
        want = np.where((want >= np.float32(0.01)) & (want <= np.float32(10.0)), want, np.float32(np.nan))
        assert np.array_equal(got, want, equal_nan=True), o


def test_an_unlimited_far_depth_still_gives_nan_where_no_ray_returns(monkeypatch):
    """CameraConfig.far = inf: the compiled clipping rejects infinite depths (rays that miss everything) as
    clip_depth does, so the render is the numpy one, NaN where nothing was hit."""
    import dataclasses

    cfg = paper()
    lo, hi = np.array([-0.3, -0.4, 0.6]), np.array([0.5, 0.4, 0.7])
    tri = (np.array([[0.0, 0.0, 0.72], [0.05, 0.0, 0.72], [0.0, 0.05, 0.72]]), np.array([[0, 1, 2]]))
    cam = dataclasses.replace(cfg.camera, far=float("inf"))
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])  # camera z = world +x: along the top
    T[:3, 3] = (-0.6, 0.0, 0.72)
    T[:3, :3] = T[:3, :3] @ np.array([[1.0, 0, 0], [0, np.cos(0.3), -np.sin(0.3)], [0, np.sin(0.3), np.cos(0.3)]])
    got = scene_mod.Open3DRenderer([tri], cam, box=(lo, hi)).render(T)
    numpy_path(monkeypatch)
    want = scene_mod.Open3DRenderer([tri], cam, box=(lo, hi)).render(T)
    assert not np.isinf(got).any()
    assert np.isnan(got).any() and np.isfinite(got).any()
    assert got.view(np.uint32).tobytes() == want.view(np.uint32).tobytes()


def test_polygon_pixels_match_the_numpy_spans():
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(3)
    cases = [np.array([[100.0, 50.0], [300.0, 50.0], [300.0, 200.0], [100.0, 200.0]]),  # horizontal edges
             np.array([[320.0, 10.0], [600.0, 240.0], [320.0, 470.0], [40.0, 240.0]]),   # vertices on pixel rows
             np.array([[-50.0, -20.0], [700.0, 100.0], [200.0, 900.0]])]                 # beyond the image
    for _ in range(40):
        pts = rng.uniform([0, 0], [640, 480], size=(int(rng.integers(3, 30)), 2))
        cases.append(pts[ConvexHull(pts).vertices])
    n_pixels = 0
    for poly in cases:
        u0, v0 = max(0, int(np.floor(poly[:, 0].min())) - 1), max(0, int(np.floor(poly[:, 1].min())) - 1)
        u1, v1 = min(639, int(np.ceil(poly[:, 0].max())) + 1), min(479, int(np.ceil(poly[:, 1].max())) + 1)
        got, ok = scene_mod.polygon_pixels(poly, u0, u1, v0, v1, 640)
        want = scene_mod._polygon_pixels(poly, u0, u1, v0, v1, 640)
        assert ok and want is not None
        assert got.dtype == want.dtype and np.array_equal(got, want)
        n_pixels += len(got)
    assert n_pixels > 10_000


def _clouds(rng, n):
    """World points around the table top (0.5, 0, 0.7) with repeated values and voxel-boundary coordinates."""
    p = rng.normal([0.5, 0.0, 0.72], [0.1, 0.1, 0.04], size=(n, 3))
    p[: n // 10] = np.round(p[: n // 10] / 0.0075) * 0.0075  # exactly on voxel faces
    p[n // 10: n // 5] = p[0]  # one voxel with many points
    return p


def test_voxel_sums_match_numpy_bit_for_bit(monkeypatch):
    rng = np.random.default_rng(11)
    clouds = [_clouds(rng, n) for n in (1, 2, 17, 5000)] + [rng.normal(size=(3000, 3)) * 0.02,
                                                            -np.abs(rng.normal(size=(500, 3)))]
    compiled = [cloud.voxel_sums(p, 0.0075) for p in clouds]
    numpy_path(monkeypatch)
    for p, a in zip(clouds, compiled):
        b = cloud.voxel_sums(p, 0.0075)
        assert bits(a.keys) == bits(b.keys) and bits(a.sums) == bits(b.sums) and bits(a.counts) == bits(b.counts)
    assert len(compiled[3].counts) > 100 and compiled[3].counts.max() >= 500


def test_merged_voxel_sums_match_numpy_bit_for_bit(monkeypatch):
    """Merging the voxel sums of overlapping parts (as the fused views' object clouds): the same keys, sums (added
    in part order; a -0.0 sum becomes 0.0 as in numpy's zeros + sum) and counts."""
    rng = np.random.default_rng(12)
    base = rng.normal(size=(4000, 3)) * 0.02
    sets = []
    for k in (2, 3, 7):
        parts = [cloud.voxel_sums(base[rng.random(len(base)) < 0.4] + rng.normal(0, 1e-4, 3), 0.0075)
                 for _ in range(k)]
        sets.append(parts)
    neg = cloud.VoxelSums(np.array([[0, 0, 0], [1, 0, 0]]), np.array([[-0.0, 1e-300, -1.0], [2.0, -0.0, 0.5]]),
                          np.array([1, 2]))
    sets.append([neg, cloud.VoxelSums.empty(), neg])
    sets.append([neg, neg, cloud.voxel_sums(base[:10], 0.0075)])
    compiled = [cloud.merge_voxel_sums(p) for p in sets]
    numpy_path(monkeypatch)
    for p, a in zip(sets, compiled):
        b = cloud.merge_voxel_sums(p)
        assert bits(a.keys) == bits(b.keys) and bits(a.sums) == bits(b.sums) and bits(a.counts) == bits(b.counts)
    assert compiled[2].counts.max() > 7


def test_plane_fit_and_object_extraction_match_numpy(monkeypatch):
    cfg = paper().perception
    results = []
    for compiled in (True, False):
        if not compiled:
            numpy_path(monkeypatch)
        rng = np.random.default_rng(5)
        out = []
        for _ in range(5):
            table = np.column_stack([rng.uniform(0.2, 0.8, 20000), rng.uniform(-0.3, 0.3, 20000),
                                     0.7 + 0.001 * rng.normal(size=20000)])
            obj = rng.uniform([0.45, -0.05, 0.69], [0.55, 0.05, 0.76], size=(3000, 3))
            pts = np.concatenate([table, obj])
            plane = cloud.fit_table_plane(table, 0.7, cfg)
            cand = cloud.extract_object(pts, plane, np.array([0.5, 0.0, 0.7]), cfg, table)
            out.append(((plane.a, plane.b, plane.c, plane.z0, plane.n_inliers), bits(cand)))
        results.append(out)
    assert results[0] == results[1]
    assert all(0 < len(c) for _, c in results[0])


def test_the_table_height_histogram_counts_what_numpy_counts():
    """kernels.z_histogram gives np.histogram's counts: heights on the edges (the last bin closed on the right),
    outside them, NaN and infinite, and the table plane's own bins."""
    rng = np.random.default_rng(11)
    bins = np.arange(0.7 - 0.03, 0.7 + 0.03 + 1e-9, 0.0025)
    z = np.concatenate([0.7 + 0.01 * rng.normal(size=5000), bins, bins[[0, -1, -1]], [0.6, 0.8, np.nan, np.inf,
                                                                                      -np.inf],
                        np.nextafter(bins, np.inf), np.nextafter(bins, -np.inf)])
    pts = np.column_stack([rng.uniform(size=len(z)), rng.uniform(size=len(z)), z])
    for edges in (bins, np.array([0.69, 0.7]), np.array([0.0, 0.5, 0.5, 1.0]), np.array([0.7])):
        with np.errstate(invalid="ignore"):
            want = np.histogram(pts[:, 2], bins=edges)[0]
        assert np.array_equal(pk.z_histogram(pts, edges), want), edges
    assert pk.z_histogram(pts, bins).sum() > 5000


def test_float32_points_keep_the_numpy_arithmetic(monkeypatch):
    """float32 clouds stay on the numpy path, whose height arithmetic is float32: the kernels' float64 would keep
    other points near the height threshold (shown on the kernel itself), and extract_object equals numpy's."""
    cfg = paper().perception
    rng = np.random.default_rng(2)
    n = 20000
    plane = cloud.TablePlane(1e-3, -2e-3, 0.7, 0.7, 1)
    x, y = rng.uniform(0.45, 0.55, n), rng.uniform(-0.05, 0.05, n)
    z = plane.c + plane.a * x + plane.b * y + cfg.object_min_height + rng.normal(0, 1e-7, n)  # at the threshold
    pts = np.column_stack([x, y, z]).astype(np.float32)
    centre = np.array([0.5, 0.0, 0.7])
    compiled = cloud.extract_object(pts, plane, centre, cfg, pts)
    c = centre
    in_f64 = pk.plane_band(pts.astype(np.float64), plane.a, plane.b, plane.c, cfg.object_min_height,
                           cfg.object_max_height, c[0], c[1], *cfg.object_half_xy, c[2] - 1.0, c[2] + 10.0)
    numpy_path(monkeypatch)
    reference = cloud.extract_object(pts, plane, centre, cfg, pts)
    assert compiled.dtype == np.float32 and bits(compiled) == bits(reference)
    assert len(in_f64) != len(reference) and 0 < len(reference) < n  # float64 arithmetic keeps other points


def test_pair_may_exist_never_misses_an_antipodal_pair():
    """The proof's compiled pair test is sound: False only where `_antipodal_pairs` finds no pair (random clouds
    with random and with antipodal normals, pairs at the width and quality limits); and it is not vacuous: it
    answers False on most clouds without pairs."""
    from avlib.grasp import kernels as gk
    from avlib.grasp.synthesis import GraspConfig, _antipodal_pairs

    cfg = GraspConfig()
    rng = np.random.default_rng(13)
    n_pairs = n_none = n_false = 0
    for trial in range(300):
        n = int(rng.integers(2, 60))
        P = rng.uniform(0.0, 0.05 if trial % 2 else 0.12, size=(n, 3))
        N = rng.normal(size=(n, 3))
        if trial % 3 == 0:  # two opposite faces: antipodal pairs across a gap near the width limit
            gap = cfg.max_width - cfg.voxel + rng.uniform(-2e-3, 1e-3)
            P[: n // 2, 0], P[n // 2:, 0] = 0.0, gap
            tilt = np.radians(rng.uniform(0, 16))  # the quality limit (150 deg) is at 15 deg for both normals
            N[:] = [np.cos(tilt), np.sin(tilt), 0.0]
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        if trial % 5 == 1:  # a normal (almost) exactly along a pair's axis: arccos near 1 magnifies rounding
            axis = P[1] - P[0]
            N[0] = axis / np.linalg.norm(axis)
            N[1] = N[0] + rng.normal(0, 1e-9, 3)
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        found = len(_antipodal_pairs(P, N, np.arange(n), cfg, slack=1e-9)[3]) > 0
        maybe = gk.pair_may_exist(P, N, cfg.max_width - cfg.voxel + 1e-9, cfg.voxel, cfg.max_width, cfg.min_quality)
        assert maybe or not found, trial
        n_pairs += found
        n_none += not found
        n_false += not maybe
    assert n_pairs >= 30 and n_none >= 30 and n_false >= 0.9 * n_none, (n_pairs, n_none, n_false)


@pytest.mark.parametrize("min_quality", [80.0, 90.0, 150.0, 170.0])
def test_pair_may_exist_is_sound_at_the_limits(min_quality):
    """Pairs a review found (a normal along the pair axis at quality exactly 150; a normal perpendicular to it
    with min_quality 80), and random pairs with one normal exactly perpendicular to or along the axis, under
    quality limits below, at and above 90 deg: the kernel never says "no pair" where the numpy search finds one."""
    from dataclasses import replace

    from avlib.grasp import kernels as gk
    from avlib.grasp.synthesis import GraspConfig, _antipodal_pairs

    cfg = replace(GraspConfig(), min_quality=min_quality)
    cases = [(np.array([[0.4463165293511011, 0.44597188080659717, 0.30623627773432854],
                        [0.4608819755573679, 0.46642417890747934, 0.32265429464274353]]),
              np.array([[0.48551487354222544, 0.6817432700294057, 0.5472672302804997],
                        [0.8038836628560326, 0.2740484663394655, 0.5278906086398538]])),
             (np.array([[0.541500877123614, 0.5423822369209481, 0.4545976683126426],
                        [0.5487832022649128, 0.5620591400612932, 0.4564978388880507]]),
              np.array([[0.8902455645357684, -0.35681421592924356, 0.28310148380958783],
                        [0.345672599178168, 0.9340102399062982, 0.090196041640355]]))]
    rng = np.random.default_rng(int(min_quality))
    for _ in range(1500):
        P = rng.uniform(0.4, 0.46, size=(2, 3))
        axis = (P[1] - P[0]) / np.linalg.norm(P[1] - P[0])
        n0 = rng.normal(size=3)
        if rng.random() < 0.5:
            n0 -= (n0 @ axis) * axis  # perpendicular to the axis
        else:
            n0 = axis + rng.normal(0, 1e-9, 3)
        n1 = rng.normal(size=3)
        cases.append((P, np.stack([n0 / np.linalg.norm(n0), n1 / np.linalg.norm(n1)])))
    n_found = 0
    for P, N in cases:
        found = len(_antipodal_pairs(P, N, np.arange(2), cfg, slack=1e-9)[3]) > 0
        assert gk.pair_may_exist(P, N, cfg.max_width - cfg.voxel + 1e-9, cfg.voxel, cfg.max_width,
                                 cfg.min_quality) or not found, (P, N)
        n_found += found
    assert n_found > 0


def test_the_no_grasp_proof_decides_the_same_without_the_pair_kernel(prism_scene, monkeypatch):
    """_axis_blocks_all with the compiled pair test and with its numpy fallback (`_antipodal_pairs`), on the fused
    states of a walk around a prism: the same verdict on every state, and the proof holds on some of them."""
    from avlib.geometry import move
    from avlib.grasp import kernels as gk
    from avlib.grasp.synthesis import GraspConfig, _axis_blocks_all, _height_curvature_ok, contact_normals
    from avlib.perception.capture import capture

    cfg = GraspConfig()
    vps = [Viewpoint(180.0, 180.0 / 7.0)]
    for d in (0, 3, 3, 5, 6, 1):
        vps.append(move(vps[-1], d))
    states = capture(prism_scene, vps).states
    inputs = []
    for s in states:
        n, curv, _ = contact_normals(s, cfg)
        inputs.append((s.object_points, s.unexplored_points, n, _height_curvature_ok(s.object_points, n, curv, cfg)))
    compiled = [_axis_blocks_all(P, U, n, ok, cfg) for P, U, n, ok in inputs]
    monkeypatch.setattr(gk, "pair_may_exist", None)
    assert [_axis_blocks_all(P, U, n, ok, cfg) for P, U, n, ok in inputs] == compiled
    monkeypatch.setattr(pk, "grid_build", None)  # and the axis cubes' test by k-d tree
    assert [_axis_blocks_all(P, U, n, ok, cfg) for P, U, n, ok in inputs] == compiled
    assert any(compiled) and not all(compiled), compiled


def test_patch_box_neighbours_are_the_numpy_ones_bit_for_bit(prism_scene, monkeypatch):
    """The compiled loops of the contact-patch test (kernels.box_neighbours, kernels.hull_links) give numpy's
    rows and float32 tangent coordinates and its hulls bit for bit, and so the same patch verdicts, on the fused states of a walk
    around a prism; and on made-up pairs that sit on the box's faces, where the float32 comparisons decide."""
    import math

    from avlib.geometry import move
    from avlib.grasp import kernels as gk
    from avlib.grasp import patch
    from avlib.grasp.synthesis import GraspConfig, _height_curvature_ok, contact_normals
    from avlib.perception.capture import capture
    from avlib.perception.normals import kdtree

    cfg = GraspConfig()
    pp = cfg.patch
    vps = [Viewpoint(180.0, 180.0 / 7.0)]
    for d in (0, 3, 3, 5):
        vps.append(move(vps[-1], d))
    inputs = []
    for s in capture(prism_scene, vps).states:
        P = s.object_points
        n, curv, _ = contact_normals(s, cfg)
        idx = np.flatnonzero(_height_curvature_ok(P, n, curv, cfg))
        r = math.sqrt(pp.half_thickness ** 2 + 2 * pp.half_size ** 2)
        inputs.append((P, n, idx, kdtree(P).query_pairs(r, output_type="ndarray")))
    # on the box's faces: neighbours at exactly +-half extents along the axes of a point with normal z
    face = np.array([[0.0, 0.0, 0.0]] + [[x, y, z] for x in (-pp.half_size, 0.0, pp.half_size)
                                          for y in (-pp.half_size, pp.half_size, 0.0)
                                          for z in (-pp.half_thickness, pp.half_thickness, 0.1, 0.0)])[:-1] + 0.3
    inputs.append((face, np.tile([0.0, 0.0, 1.0], (len(face), 1)), np.arange(len(face)),
                   np.array([(i, j) for i in range(len(face)) for j in range(i + 1, len(face))], np.int64)))
    # half extents whose float32 rounds up (0.1): a neighbour at exactly float32(0.1) is inside for numpy's float32
    # comparison and outside for a float64 one
    h32 = float(np.float32(0.1))
    wide = dataclasses.replace(pp, half_thickness=0.1, half_size=0.1)
    edge = np.array([[0.0, 0.0, 0.0], [h32, 0.0, 0.0], [0.0, h32, 0.0], [0.0, 0.0, h32], [h32, h32, h32]])
    edge_in = (edge, np.tile([0.0, 0.0, 1.0], (5, 1)), np.arange(5), np.array([(0, j) for j in range(1, 5)], np.int64))

    def hull(P, n, idx, prs):  # the hull rounds' input as patch_ok builds it, every row's sector points
        rows, yl, zl = patch._box_neighbours(P, n, idx, prs, pp)
        rmax, VY, VZ = patch._sector_farthest(rows, yl, zl, len(idx), pp.sectors)
        flat = np.flatnonzero(rmax > 0)
        vy, vz, vrow = patch._surrounded_rows(VY[flat], VZ[flat], flat // pp.sectors)
        live, nxt = patch._convex_hull(vy, vz, vrow, pp.sectors)
        return live, nxt[live]

    def run():
        return [(patch._box_neighbours(P, n, idx, prs, pp), hull(P, n, idx, prs),
                 patch.patch_ok(P, n, idx, pp, pairs=prs)) for P, n, idx, prs in inputs]

    compiled = run()
    edge_compiled = patch._box_neighbours(*edge_in, wide)
    assert len(edge_compiled[0]) == 8  # every neighbour on the faces, in both directions
    monkeypatch.setattr(gk, "box_neighbours", None)
    monkeypatch.setattr(gk, "hull_links", None)
    monkeypatch.setattr(gk, "scatter_max", None)
    assert all(bits(a) == bits(b) for a, b in zip(edge_compiled, patch._box_neighbours(*edge_in, wide)))
    for (cb, ch, cok), (nb, nh, nok) in zip(compiled, run()):
        assert all(a.dtype == b.dtype and bits(a) == bits(b) for a, b in zip(cb, nb))
        assert all(bits(a) == bits(b) for a, b in zip(ch, nh))
        assert np.array_equal(cok, nok)
    assert sum(len(b[0]) for b, _, _ in compiled) > 1000 and any(ok.any() for _, _, ok in compiled)
    assert sum(len(h[0]) for _, h, _ in compiled) > 100 and len(compiled[-1][0][0]) > 0


def test_scatter_max_is_numpys_maximum_at():
    """kernels.scatter_max does what np.maximum.at does, repeated keys, zeros, infinities and NaN included."""
    from avlib.grasp import kernels as gk

    rng = np.random.default_rng(3)
    key = rng.integers(0, 40, 2000)
    vals = rng.normal(size=2000)
    vals[::97] = np.nan
    vals[::89] = np.inf
    vals[::83] = 0.0
    vals[::79] = -0.0  # ties of +0.0 and -0.0: numpy takes the incoming value
    for start in (np.zeros(40), -np.zeros(40), np.full(40, -np.inf), np.where(np.arange(40) % 7 == 0, np.nan, 0.5)):
        want, got = start.copy(), start.copy()
        with np.errstate(invalid="ignore"):  # NaN in, NaN out
            np.maximum.at(want, key, vals)
        gk.scatter_max(got, key, vals)
        assert bits(got) == bits(want)


def test_base_frames_are_the_numpy_ones_bit_for_bit(monkeypatch):
    """The compiled base frames give numpy's rotations and validity bit for bit (signed zeros and NaN included):
    random pairs at every scale, axes along the world axes and their negatives, vertical and near-vertical closing
    axes (invalid), and a pair of equal points."""
    from avlib.grasp import collision
    from avlib.grasp import kernels as gk

    rng = np.random.default_rng(8)
    p2 = rng.normal(size=(3000, 3)) * rng.uniform(1e-4, 1.0, (3000, 1))
    d = rng.normal(size=(3000, 3)) * rng.uniform(1e-4, 0.1, (3000, 1))
    axes = np.concatenate([np.eye(3), -np.eye(3), [[0.0, 1e-4, 1.0], [1e-3, 0.0, -1.0], [0.0, -0.0, 1.0],
                                                   [0.0, 0.0, 0.0], [-0.0, 0.5, 0.0]]]) * 0.03
    d = np.concatenate([d, axes])
    p2 = np.concatenate([p2, np.zeros((len(axes), 3))])
    p1 = p2 + d
    with np.errstate(invalid="ignore", divide="ignore"):
        got = collision.base_frames(p1, p2)
        monkeypatch.setattr(gk, "base_frames", None)
        want = collision.base_frames(p1, p2)
    assert bits(got[0]) == bits(want[0]) and bits(got[1]) == bits(want[1])
    assert 0 < int((~want[1]).sum()) < 10


def test_first_distinct_rows_are_numpys_unique_first_rows():
    """kernels.first_distinct keeps what np.unique(axis=0, return_index=True) keeps, in order of first occurrence
    and capped: repeated rows, rows equal but for the sign of a zero, rows differing in one coordinate."""
    from avlib.grasp import kernels as gk

    rng = np.random.default_rng(4)
    base = np.round(rng.normal(size=(60, 3)), 1)
    w = np.concatenate([base, base[::-1], base[:5] * [1.0, 1.0, -1.0], [[0.0, 0.0, 0.0], [-0.0, 0.0, -0.0]],
                        base[:7] + [0.0, 0.0, 1e-12]])
    for cap in (1, 5, 40, 96, 1000):
        want = np.sort(np.unique(w, axis=0, return_index=True)[1])[:cap]
        assert np.array_equal(gk.first_distinct(w, cap), want), cap


def _tree_count(U, q, r, cap, zmin=-np.inf):
    from avlib.perception.normals import kdtree

    dist, _ = kdtree(U[U[:, 2] >= zmin]).query(q, k=cap, distance_upper_bound=r)
    return np.isfinite(dist.reshape(len(q), -1)).sum(axis=1)


def test_near_points_count_what_the_kd_tree_finds():
    """NearPoints' grid counts (capped, above zmin) are the k-d tree's on lattice-like and random clouds, for
    several radii and cell sizes (a cell smaller or larger than the radius), queries inside and outside the cloud."""
    from avlib.perception.normals import NearPoints

    rng = np.random.default_rng(5)
    n_nonzero = 0
    for trial in range(40):
        if trial % 2:
            g = np.stack(np.meshgrid(*[np.arange(12) * 0.0075] * 3, indexing="ij"), -1).reshape(-1, 3)
            U = (g + rng.uniform(-0.1, 0.1, 3))[rng.random(len(g)) < 0.6]
        else:
            U = rng.uniform(-0.05, 0.05, (int(rng.integers(1, 3000)), 3))
        q = np.concatenate([U[rng.integers(0, len(U), 200)] + rng.normal(0, 0.01, (200, 3)),
                            rng.uniform(-0.3, 0.3, (50, 3))])
        r = float(rng.choice([0.003, 0.01125, 0.0125, 0.05]))
        cell = float(rng.choice([0.5 * r, r, 3 * r]))
        zmin = -np.inf if trial % 3 else float(np.median(U[:, 2]))
        near = NearPoints(U, cell)
        assert near._grid is not None
        for cap in (1, 4, 50):
            got = near.count(q, r, cap, zmin)
            assert np.array_equal(got, _tree_count(U, q, r, cap, zmin)), (trial, cap)
            n_nonzero += int((got > 0).sum())
    assert n_nonzero > 1000


def test_near_points_leave_points_at_the_radius_to_the_kd_tree():
    """Points within a few ulps of the radius (where the grid's and the tree's squared distances may round apart)
    are marked ambiguous and counted by the tree, which gives its own answer on them."""
    from avlib.perception.normals import NearPoints

    rng = np.random.default_rng(9)
    r = 0.01125
    q = np.stack(np.meshgrid(*[np.arange(7) * 0.05] * 3, indexing="ij"), -1).reshape(-1, 3)[:300]  # far apart
    u = rng.normal(size=(300, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    scale = 1.0 + rng.choice([-4e-16, -2e-16, 0.0, 2e-16, 4e-16], 300)
    U = q + r * scale[:, None] * u  # one point per query, at the radius up to a few ulps
    near = NearPoints(U, r)
    counts, amb = near.status(q, r, 4)
    expected = _tree_count(U, q, r, 4)
    assert amb.sum() >= 250 and 0 < expected.sum() < len(q)
    assert np.array_equal(near.count(q, r, 4), expected)


def test_near_points_without_a_grid_ask_the_kd_tree(monkeypatch):
    """Non-finite queries or no numba: the tree answers (and refuses a NaN query as it would alone)."""
    from avlib.perception.normals import NearPoints

    rng = np.random.default_rng(2)
    U = rng.uniform(0, 0.05, (500, 3))
    q = rng.uniform(0, 0.05, (100, 3))
    expected = _tree_count(U, q, 0.01, 4)
    bad = q.copy()
    bad[3] = np.nan
    assert NearPoints(U, 0.01).status(bad, 0.01, 4) is None
    with pytest.raises(ValueError, match="finite"):
        NearPoints(U, 0.01).count(bad, 0.01, 4)
    monkeypatch.setattr(pk, "grid_build", None)
    near = NearPoints(U, 0.01)
    assert near._grid is None and np.array_equal(near.count(q, 0.01, 4), expected)


def test_any_near_answers_as_a_tree_of_both_clouds():
    """any_near over two clouds is `kdtree(union).query(q, k=1, distance_upper_bound=r)[0] < r`, also where one
    cloud has a point within r and the other one at the radius (ambiguous), and None (ask the tree) when a query
    has no hit and is ambiguous in one of the clouds."""
    from avlib.perception.normals import NearPoints, any_near, kdtree

    rng = np.random.default_rng(12)
    r = 0.0125
    q = np.stack(np.meshgrid(*[np.arange(8) * 0.06] * 3, indexing="ij"), -1).reshape(-1, 3)  # far apart
    u = rng.normal(size=(len(q), 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    A = q + r * (1.0 + rng.choice([-2e-16, 0.0, 2e-16], len(q)))[:, None] * u  # at the radius: ambiguous
    hit = rng.random(len(q)) < 0.5
    B = np.concatenate([q[hit] + rng.uniform(-0.5, 0.5, (hit.sum(), 3)) * r,  # well inside
                        q[~hit] + 3 * r])  # well outside
    clouds = (NearPoints(A, r), NearPoints(B, r))
    assert any_near(clouds, q, r) is None  # the queries without a hit in B are ambiguous in A
    want = kdtree(np.concatenate([A, B])).query(q[hit], k=1, distance_upper_bound=r)[0] < r
    assert want.all() and np.array_equal(any_near(clouds, q[hit], r), want)
    far = q + 0.02  # nothing of A or B within r
    assert np.array_equal(any_near(clouds, far, r), np.zeros(len(q), bool))
    free = q[hit] + rng.uniform(-0.3, 0.3, (hit.sum(), 3)) * r
    want = kdtree(np.concatenate([A, B])).query(free, k=1, distance_upper_bound=r)[0] < r
    got = any_near((NearPoints(B, r), NearPoints(B[:1], r)), free, r)
    assert got is not None and np.array_equal(got, kdtree(B).query(free, k=1, distance_upper_bound=r)[0] < r)


def test_near_points_of_a_huge_spread_ask_the_kd_tree():
    """Finite points whose spread overflows (hi - lo = inf) would need infinitely many cells: no grid, the tree."""
    from avlib.perception.normals import NearPoints

    U = np.array([[-1e308, 0.0, 0.0], [1e308, 0.0, 0.0], [0.0, 0.0, 0.0], [0.005, 0.0, 0.0]])
    near = NearPoints(U, 0.01)
    assert near._grid is None
    assert np.array_equal(near.count(np.zeros((1, 3)), 0.01, 4), [2])


def test_normals_are_oriented_the_same_without_the_grid(prism_scene, monkeypatch):
    """contact_normals (outward orientation by counts of unexplored points) with the grid and with k-d trees only,
    on the fused states of a walk around a prism: the same normals bit for bit."""
    from avlib.geometry import move
    from avlib.grasp.synthesis import GraspConfig, contact_normals
    from avlib.perception.capture import capture

    vps = [Viewpoint(180.0, 180.0 / 7.0)]
    for d in (0, 3, 3, 5):
        vps.append(move(vps[-1], d))
    states = capture(prism_scene, vps).states
    with_grid = [contact_normals(s, GraspConfig())[0] for s in states]
    monkeypatch.setattr(pk, "grid_build", None)
    assert [bits(n) for n in with_grid] == [bits(contact_normals(s, GraspConfig())[0]) for s in states]


def test_keep_masks_are_the_numpy_ones(prism_scene, monkeypatch):
    """The occlusion update's compiled keep mask is the numpy one on every lattice point, for views over the
    viewsphere (points behind the camera and outside the image included) and each keep_outside rule."""
    import avlib.perception.state as st
    from avlib.perception.capture import capture

    vps = [Viewpoint(180.0, 180.0 / 7.0), Viewpoint(0.0, 0.0), Viewpoint(33.0, 85.0), Viewpoint(270.0, 60.0)]
    cap = capture(prism_scene, vps)
    lat = cap.states[0].lattice
    cam = paper().camera
    rng = np.random.default_rng(4)
    P = np.concatenate([lat.candidates, rng.uniform(-1, 1, (2000, 3)) + np.array([0.5, 0, 0.9])])
    rules = [False, True, rng.random(len(P)) < 0.5]
    got = [[st.keep_mask(P, v, lat.table_z, cam, keep_outside=r) for r in rules] for v in cap.views]
    monkeypatch.setattr(pk, "keep_mask", None)
    ref = [[st.keep_mask(P, v, lat.table_z, cam, keep_outside=r) for r in rules] for v in cap.views]
    for g, r in zip(got, ref):
        for a, b in zip(g, r):
            assert np.array_equal(a, b)
    assert 0.05 < np.mean([m.mean() for m in sum(ref, [])]) < 0.95  # both kept and deleted points
    near = paper().camera.near
    assert st.near_as_numpy_compares(near) == np.float32(near)
    assert isinstance(st.near_as_numpy_compares(np.float64(near)), np.float64)


def test_keep_masks_of_a_float64_depth_and_bad_masks(prism_scene, monkeypatch):
    """A hand-made view with a float64 depth image (compared in float64 by numpy, so the float32 kernel must not
    take it) gives the numpy mask, and a keep_outside mask of the wrong length is refused."""
    import dataclasses

    import avlib.perception.state as st
    from avlib.perception.capture import capture

    cap = capture(prism_scene, [Viewpoint(180.0, 180.0 / 7.0)])
    lat, view = cap.states[0].lattice, cap.views[0]
    cam = paper().camera
    P = lat.candidates
    u, v, Z, inside = st.image_pixels(P, view.camera_pose, cam)
    idx = np.flatnonzero(inside)
    D = np.full((cam.height, cam.width), np.nan)
    # each pixel just beyond the occlusion limit of the last point on it (in float64): deleted there, while the
    # depth rounded to float32 falls below the limit for about half of them (kept)
    D[v[idx].astype(np.int64), u[idx].astype(np.int64)] = 0.99 * Z[idx] * (1 + 1e-12)
    v64 = dataclasses.replace(view, depth=D)
    got = st.keep_mask(P, v64, lat.table_z, cam, keep_outside=True)
    assert not np.array_equal(got, st.keep_mask(P, dataclasses.replace(view, depth=D.astype(np.float32)),
                                                lat.table_z, cam, keep_outside=True))
    with pytest.raises(ValueError, match="one per point"):
        st.keep_mask(P, view, lat.table_z, cam, keep_outside=np.ones(len(P) - 1, bool))
    as_list = st.keep_mask(P, view, lat.table_z, cam, keep_outside=[True] * len(P))
    monkeypatch.setattr(pk, "keep_mask", None)
    assert np.array_equal(got, st.keep_mask(P, v64, lat.table_z, cam, keep_outside=True))
    assert np.array_equal(as_list, st.keep_mask(P, view, lat.table_z, cam, keep_outside=np.ones(len(P), bool)))


def test_the_rectangle_shortcut_answers_as_numpy(monkeypatch):
    """The compiled support-polygon test of extract_object's shortcut gives the numpy answer on random clouds and
    rectangles (both are sound; on such inputs they pick the same extreme points)."""
    from avlib.perception.cloud import _rectangle_inside_hull

    rng = np.random.default_rng(8)
    cases = []
    for _ in range(1500):
        xy = rng.uniform(-1, 1, (int(rng.integers(3, 400)), 2)) * rng.uniform(0.1, 2, 2)
        lo = rng.uniform(-1, 0.5, 2)
        cases.append((xy, lo, lo + rng.uniform(0, 0.8, 2)))
    got = [_rectangle_inside_hull(*c) for c in cases]
    monkeypatch.setattr(pk, "rectangle_inside_support", None)
    assert got == [_rectangle_inside_hull(*c) for c in cases]
    assert 300 < sum(got) < 1200



def test_point_bounds_say_what_min_max_and_ptp_say():
    """kernels.point_bounds(P) gives P's per-axis minimum and maximum, and ok = np.isfinite(np.ptp(P, axis=0)).all():
    finite points whose per-axis spread does not overflow; NaN or inf anywhere (also in the first row) or a spread
    of 2e308 says no."""
    rng = np.random.default_rng(5)
    cases = [rng.uniform(-1, 1, (n, 3)) for n in (1, 2, 7, 1000)]
    for v in (np.nan, np.inf, -np.inf):
        for row in (0, 500, 999):
            P = rng.uniform(-1, 1, (1000, 3))
            P[row, row % 3] = v
            cases.append(P)
    cases.append(np.array([[-1e308, 0.0, 0.0], [1e308, 0.0, 0.0]]))
    cases.append(np.array([[-1e308, 0.0, 0.0], [1e307, 0.0, 0.0]]))
    cases.append(rng.uniform(-1, 1, (50, 6))[:, ::2])  # not contiguous
    with np.errstate(over="ignore", invalid="ignore"):
        want = [bool(np.isfinite(np.ptp(P, axis=0)).all()) for P in cases]
    got = [bool(pk.point_bounds(P)[2]) for P in cases]
    assert got == want and True in want and False in want
    for P, ok in zip(cases, want):
        if ok:
            lo, hi, _ = pk.point_bounds(P)
            assert np.array_equal(lo, P.min(axis=0)) and np.array_equal(hi, P.max(axis=0))

