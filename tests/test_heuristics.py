"""2-D heuristic, 3-D heuristic and information gain (docs/method.md M4.4-M4.6), their visibility model
(avlib.policies.visibility) and the original's direction sort."""
from __future__ import annotations

import math
from functools import cmp_to_key
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import ndimage

from avlib.config import paper
from avlib.geometry import DIRECTIONS, Viewpoint, camera_pose, chord_distance, is_valid, move, viewpoint_position
from avlib.perception.capture import capture
from avlib.perception.cloud import observe
from avlib.perception.state import keep_mask
from avlib.policies import make_policy
from avlib.policies.heuristics import (
    DIAGONALS,
    INFOGAIN_VIEWPOINTS,
    Heuristic2D,
    Heuristic3D,
    InfoGain,
    close_binary,
    direction_before,
    effective_steps,
    insertion_sort,
    project_mask,
    sort_directions,
)
from avlib.policies.visibility import (
    VisibilityModel,
    estimate_normals,
    image_patch_visible,
    sample_stride,
    surrounded,
    useful_unexplored,
    zbuffer_visible,
)
from avlib.sim.scene import Scene

CFG = paper()
START = Viewpoint(180.0, 180.0 / 7.0)
V = CFG.perception.voxel
N, NE, E, SE, S, SW, W, NW = range(8)


# ---------------------------------------------------------------------------------------------------------
# fixed data: the 34 views, effective steps, strides


def test_infogain_viewpoints_are_exactly_the_34_of_the_original():
    vps = INFOGAIN_VIEWPOINTS
    assert len(vps) == 34
    assert vps[0] == Viewpoint(180.0, 180.0 / 6.5) and abs(vps[0].polar - 27.6923) < 1e-4
    assert [v.azimuth for v in vps[1:10]] == [0, 40, 80, 120, 160, 200, 240, 280, 320]
    ring = [60, 80, 100, 120, 140, 160, 200, 220, 240, 260, 280, 300]
    assert [v.azimuth for v in vps[10:22]] == ring and [v.azimuth for v in vps[22:34]] == ring
    assert {v.polar for v in vps[1:10]} == {22.5}
    assert {v.polar for v in vps[10:22]} == {45.0} and {v.polar for v in vps[22:34]} == {67.5}
    assert all(v.polar <= 85 and is_valid(v, CFG.viewsphere) for v in vps)
    assert len(set(vps)) == 34


def test_effective_steps_is_summed_chords_over_one_step_arc():
    path = [INFOGAIN_VIEWPOINTS[0], INFOGAIN_VIEWPOINTS[3], INFOGAIN_VIEWPOINTS[30], INFOGAIN_VIEWPOINTS[30]]
    r = CFG.viewsphere.radius
    expected = sum(chord_distance(a, b, r) for a, b in zip(path, path[1:])) / (r * math.radians(20))
    assert effective_steps(path, CFG) == pytest.approx(expected, rel=1e-12)
    # one 20 deg compass move: chord / arc = 2 sin(10 deg) / (20 deg in rad)
    assert effective_steps([START, move(START, N)]) == pytest.approx(2 * math.sin(math.radians(10))
                                                                      / math.radians(20), rel=1e-9)
    assert effective_steps([START]) == 0.0 and effective_steps([]) == 0.0


def test_sample_stride_rounds_like_cpp():
    assert [sample_stride(n, 1000) for n in (0, 1, 1499, 1500, 2499, 2500, 10_000)] == [1, 1, 1, 2, 2, 3, 10]
    assert sample_stride(5000, 2000) == 3  # 2.5 rounds up (C++ round), not to even


# ---------------------------------------------------------------------------------------------------------
# 4.5.3 step 5: the direction sort


@pytest.mark.parametrize("scores, head", [
    ([100, 90, 0, 0, 0, 0, 0, 0], NE),   # diagonal within 20 of a straight direction wins
    ([100, 79, 0, 0, 0, 0, 0, 0], N),    # straight leads by >= 20
    ([100, 80, 0, 0, 0, 0, 0, 0], N),    # exactly 20: the higher one wins
    ([0, 85, 100, 0, 0, 0, 0, 95], NW),  # NW beats E (within 20) and SE (same class, higher)
    ([100, 100, 100, 100, 100, 100, 100, 100], NE),
    ([60, 0, 100, 0, 90, 0, 0, 0], E),   # straight vs straight: higher first
])
def test_direction_sort_hand_examples(scores, head):
    assert sort_directions(scores)[0] == head


def test_direction_sort_full_order_hand_worked():
    # keys: N 100, NE 90+20, diagonals at 0 -> 20, straight at 0 -> 0; stable within equal keys
    assert sort_directions([100, 90, 0, 0, 0, 0, 0, 0]) == [NE, N, SE, SW, NW, E, S, W]
    # same class ties keep the N..NW order; a straight beats a diagonal on an exactly 20-point lead
    assert sort_directions([50, 30, 50, 30, 0, 0, 0, 0]) == [N, E, NE, SE, SW, NW, S, W]
    # without the preference: plain descending, stable
    assert sort_directions([10, 30, 30, 20, 0, 0, 0, 5], diagonal_pref=False) == [NE, E, SE, N, NW, S, SW, W]


def test_insertion_sort_follows_libstdcxx_step_by_step_for_a_non_transitive_comparator():
    # before(x, y) holds only for these pairs: d before c, c before b, b before d (a cycle), and a before
    # nothing. Hand trace of std::__insertion_sort on [a, b, c, d]:
    #   i=1 b: not before a; unguarded insert: not before a -> [a, b, c, d]
    #   i=2 c: not before a; c before b -> shift b right; c not before a -> [a, c, b, d]
    #   i=3 d: not before a; d before b? no -> stays -> [a, c, b, d]
    rel = {("d", "c"), ("c", "b"), ("b", "d")}
    before = lambda x, y: (x, y) in rel  # noqa: E731
    assert insertion_sort(list("abcd"), before) == list("acbd")
    # rock-paper-scissors: every element moves to the front when it beats the current first one
    beats = {("p", "r"), ("s", "p"), ("r", "s")}
    rps = lambda x, y: (x, y) in beats  # noqa: E731
    assert insertion_sort(list("rps"), rps) == list("spr")
    assert insertion_sort(list("rsp"), rps) == list("prs")


@given(st.lists(st.integers(0, 100), min_size=8, max_size=8))
def test_direction_sort_is_a_key_sort_and_the_comparator_is_a_strict_weak_order(scores):
    """With the rule of 4.5.3 the comparator is in fact transitive: it orders by key = score + 20 for
    diagonals (straight first on equal keys), so the emulated insertion sort equals a stable key sort."""
    key = lambda d: (-(scores[d] + (20 if d in DIAGONALS else 0)), d in DIAGONALS, d)  # noqa: E731
    assert sort_directions(scores) == sorted(range(8), key=key)
    entries = list(enumerate(scores))
    cmp = lambda a, b: -1 if direction_before(a, b) else (1 if direction_before(b, a) else 0)  # noqa: E731
    assert [d for d, _ in sorted(entries, key=cmp_to_key(cmp))] == sort_directions(scores)


# ---------------------------------------------------------------------------------------------------------
# 4.4 pieces: closing and projection


def test_close_binary_border_modes():
    rng = np.random.default_rng(3)
    S19 = np.ones((19, 19), bool)
    for _ in range(6):
        img = rng.random((70, 90)) < 0.01
        img[0, 0] = img[69, 45] = True
        cv = ndimage.binary_erosion(ndimage.binary_dilation(img, S19), S19, border_value=1)
        assert np.array_equal(close_binary(img, 19, "opencv"), cv)
        assert np.array_equal(close_binary(img, 19, "scipy"), ndimage.binary_closing(img, S19))
    corner = np.zeros((60, 60), bool)
    corner[:3, :3] = True  # a blob on the image border survives OpenCV's closing, not scipy's default
    assert close_binary(corner, 19, "opencv")[:3, :3].all()
    assert not close_binary(corner, 19, "scipy").any()
    with pytest.raises(ValueError):
        close_binary(corner, 18)


def test_project_mask_uses_the_minus_one_pixel_offset():
    cam = CFG.camera
    T = camera_pose(START)
    p_cam = np.array([(100 - cam.cx) * 0.5 / cam.fx, (200 - cam.cy) * 0.5 / cam.fy, 0.5])
    p = T[:3, :3] @ p_cam + T[:3, 3]  # projects to u = 100, v = 200 exactly
    assert np.argwhere(project_mask(p[None], T, cam)).tolist() == [[199, 99]]
    assert np.argwhere(project_mask(p[None], T, cam, offset=0)).tolist() == [[200, 100]]


# ---------------------------------------------------------------------------------------------------------
# 4.5.1 useful points


def test_useful_unexplored_is_the_exact_union_of_boxes():
    rng = np.random.default_rng(7)
    P = rng.uniform([0.40, -0.05, 0.14], [0.50, 0.05, 0.20], (40, 3))
    n = rng.normal(size=(40, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    U = rng.uniform([0.30, -0.15, 0.10], [0.60, 0.15, 0.30], (4000, 3))
    got = useful_unexplored(P, n, U, table_height=0.125)
    from avlib.policies.visibility import tangent_frames
    e1, e2 = tangent_frames(n)
    d = U[:, None, :] - P[None]
    inside = ((np.abs(np.einsum("upk,pk->up", d, n)) <= 0.08) & (np.abs(np.einsum("upk,pk->up", d, e1)) <= 0.015)
              & (np.abs(np.einsum("upk,pk->up", d, e2)) <= 0.015)).any(1) & (U[:, 2] >= 0.135)
    assert got.sum() > 100 and np.array_equal(got, inside)
    # one point with a horizontal normal: a 16 x 3 x 3 cm box along x
    q = np.array([[0.45, 0.0, 0.20]])
    pts = np.array([[0.45 + 0.079, 0, 0.20], [0.45 - 0.079, 0.014, 0.214], [0.45 + 0.081, 0, 0.20],
                    [0.45, 0.016, 0.20], [0.45, 0.0, 0.134]])
    assert useful_unexplored(q, np.array([[1.0, 0, 0]]), pts, 0.125, table_margin=0.01).tolist() == \
        [True, True, False, False, False]


# ---------------------------------------------------------------------------------------------------------
# 4.5.2 visibility


def _wall(vp: Viewpoint, dist: float, half: float, spacing: float = V):
    """A square wall of points facing the camera at `vp`, `dist` m in front of it (plus its frame)."""
    T = camera_pose(vp)
    g = np.arange(-half, half + 1e-9, spacing)
    xx, yy = np.meshgrid(g, g)
    pc = np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, dist)], 1)
    return pc @ T[:3, :3].T + T[:3, 3], T


def _cam_points(T, pc):
    return np.asarray(pc, float) @ T[:3, :3].T + T[:3, 3]


def test_ray_cast_visibility_decides_like_a_zbuffer_on_simple_scenes():
    vp = Viewpoint(200.0, 40.0)
    wall, T = _wall(vp, 0.30, 0.03)
    normals = estimate_normals(wall)
    h = V  # patch side 2 v -> half-size 1 v; the z-buffer splats squares of the same half-size
    behind = _cam_points(T, [[0, 0, 0.36], [0.02, -0.02, 0.34], [-0.025, 0.01, 0.40]])
    front = _cam_points(T, [[0, 0, 0.25], [0.01, 0.01, 0.29]])
    beside = _cam_points(T, [[0.08, 0, 0.36], [0, -0.09, 0.36], [-0.07, 0.07, 0.45]])
    pts = np.vstack([behind, front, beside])
    expected = [False] * 3 + [True] * 5
    model = VisibilityModel(wall, normals, pts, V, patch=2.0, mutual=False)
    cam = viewpoint_position(vp)
    assert model.visible(pts, cam).tolist() == expected
    assert zbuffer_visible(pts, wall, T, CFG.camera, h).tolist() == expected
    # nothing in front at all: visible
    empty = VisibilityModel(np.zeros((0, 3)), np.zeros((0, 3)), pts, V, mutual=False)
    assert empty.visible(pts, cam).all()
    # a cloud of points around the wall's shadow: both tests agree away from the silhouette band
    rng = np.random.default_rng(0)
    pc = np.column_stack([rng.uniform(-0.06, 0.06, 600), rng.uniform(-0.06, 0.06, 600), rng.uniform(0.2, 0.5, 600)])
    cloud = _cam_points(T, pc)
    ours = model.visible(cloud, cam)
    ref = zbuffer_visible(cloud, wall, T, CFG.camera, h)
    # where the line of sight crosses the wall plane (camera frame): distance to the patch square's edge
    at = np.abs(pc[:, :2] * 0.30 / pc[:, 2:3])
    edge = 0.03 + h
    away = (np.abs(at.max(1) - edge) > 0.002) | (pc[:, 2] < 0.30)
    assert 0.2 < ref.mean() < 0.9
    assert np.array_equal(ours[away], ref[away])
    assert (ours == ref).mean() >= 0.97
    # the original's image-patch rule draws the silhouette a little tighter, otherwise the same
    orig = image_patch_visible(cloud, wall, np.zeros((0, 3)), T, CFG.camera, V, stages=(1,))
    assert (orig == ours).mean() >= 0.9 and (orig[away] == ours[away]).mean() >= 0.95


def test_block_of_unexplored_points_shows_only_its_camera_facing_layer():
    # a solid 10 x 10 x 5 lattice block centred under the camera looking straight down
    c = np.asarray(CFG.viewsphere.centre)
    g = np.arange(10) * V
    xx, yy, zz = np.meshgrid(g - g.mean(), g - g.mean(), np.arange(5) * V, indexing="ij")
    block = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], 1) + c + [0, 0, 0.02]
    top = np.isclose(block[:, 2], block[:, 2].max())
    model = VisibilityModel(np.zeros((0, 3)), np.zeros((0, 3)), block, V, patch=0)
    above = Viewpoint(180.0, 0.0)
    assert np.array_equal(model.visible(block, viewpoint_position(above)), top)
    # seen 60 deg off the vertical, the whole top layer still counts, the inside never
    oblique = Viewpoint(180.0, 60.0)
    vis = model.visible(block, viewpoint_position(oblique))
    lo, hi = block.min(0), block.max(0)
    interior = np.all((block > lo + 1e-6) & (block < hi - 1e-6), axis=1)
    assert vis[top].all() and not vis[interior].any()
    # and that is what the original's image-patch rule says (sampled: it is slow)
    idx = np.arange(0, len(block), 3)
    ref = image_patch_visible(block[idx], np.zeros((0, 3)), block, camera_pose(oblique), CFG.camera, V)
    assert (ref == vis[idx]).mean() >= 0.95


def test_cube_map_quantisation_of_the_slab_test_matches_exact_directions():
    rng = np.random.default_rng(5)
    g = np.arange(12) * V
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + [0.4, -0.04, 0.13]
    U = lattice[rng.random(len(lattice)) < 0.6]
    model = VisibilityModel(np.zeros((0, 3)), np.zeros((0, 3)), U, V, patch=0)
    nb = model.neighbours(U)
    for vp in INFOGAIN_VIEWPOINTS[::5]:
        cam = viewpoint_position(vp)
        assert (surrounded(nb, U, cam) == surrounded(nb, U, cam, exact=True)).mean() >= 0.98
    # points away from the lattice have no neighbours: never hidden by it
    far = np.array([[2.0, 2.0, 2.0], U.max(0) + 2 * V])
    assert model.boundary(far, viewpoint_position(START)).all()


# ---------------------------------------------------------------------------------------------------------
# the policies on a rendered scene


@pytest.fixture(scope="module")
def prism():
    """A prism seen from the start view only (robot side, azimuth 180): its far side (+x) is unexplored."""
    scene = Scene("prism_10x8x4", yaw_deg=30)
    yield SimpleNamespace(scene=scene, state=capture(scene, [START]).state)
    scene.close()


def _revealed(scene, state, points: np.ndarray, vp: Viewpoint) -> int:
    """How many of `points` a real view from `vp` shows to be free (the perception update deletes them)."""
    view = observe(*scene.render(vp), vp, CFG)
    return int((~keep_mask(points, view, state.table_height, CFG.camera, keep_outside=True)).sum())


def test_3d_heuristic_moves_towards_the_occluded_side(prism):
    pol = Heuristic3D()
    d = pol.choose(prism.state, [START])
    tr = pol.last
    assert 0 <= d < 8 and tr.valid[d] and tr.n_useful > 100
    opposite = (d + 4) % 8
    uv = pol.visibility(prism.state)
    here = uv.counts([START])[0]
    assert tr.raw[d] > tr.raw[opposite] and tr.raw_step[d] > here
    assert tr.scores.max() == 100 and tr.scores[d] >= 80
    # the camera really sees more of the useful unexplored space there than in the opposite direction
    target = move(START, d)
    assert _revealed(prism.scene, prism.state, uv.samples, target) > \
        2 * _revealed(prism.scene, prism.state, uv.samples, move(START, opposite))
    # ... on the far side of the object
    obj_x = prism.state.object_points[:, 0].mean()
    assert uv.samples[uv.visible(target)][:, 0].mean() > obj_x


def test_2d_heuristic_moves_towards_the_occluded_side(prism):
    pol = Heuristic2D()
    d = pol.choose(prism.state, [START])
    tr = pol.last
    opposite = (d + 4) % 8
    assert tr.valid[d] and tr.raw[d] == tr.raw.max() and tr.raw[d] > 2 * tr.raw[opposite]
    obj, U = prism.state.object_points, prism.state.unexplored_points
    band = U[(U[:, 2] >= obj[:, 2].min()) & (U[:, 2] <= obj[:, 2].max() + 0.05)]
    # (measured 564 vs 296 points; the first view's swept column, docs/choices.md C3, holds points behind the
    # prism that the opposite view also frees: 335 vs 62 before it)
    assert _revealed(prism.scene, prism.state, band, move(START, d)) > \
        1.5 * _revealed(prism.scene, prism.state, band, move(START, opposite))


def test_infogain_jumps_to_a_view_that_sees_more_than_home(prism):
    pol = InfoGain()
    vp = pol.choose(prism.state, [START])
    tr = pol.last
    assert vp in INFOGAIN_VIEWPOINTS and vp == INFOGAIN_VIEWPOINTS[tr.choice]
    assert tr.raw[tr.choice] == tr.raw.max() > tr.raw[0]
    assert int(np.argmax(tr.raw)) == tr.choice  # first maximum
    U = prism.state.unexplored_points
    above = U[U[:, 2] >= prism.state.table_height + 0.01]
    assert _revealed(prism.scene, prism.state, above, vp) > _revealed(prism.scene, prism.state, above,
                                                                      INFOGAIN_VIEWPOINTS[0])


@pytest.mark.parametrize("name", ["heuristic2d", "heuristic3d"])
def test_step_heuristics_never_choose_an_invalid_move(prism, name):
    pol = make_policy(name, CFG)
    for vp in (Viewpoint(180, 80), Viewpoint(150, 84), Viewpoint(0, 85), Viewpoint(270, 70), START):
        d = pol.choose(prism.state, [START, vp])
        assert isinstance(d, int) and 0 <= d < 8
        assert is_valid(move(vp, d), CFG.viewsphere), (name, vp, DIRECTIONS[d])
        tr = pol.last
        assert np.all(tr.raw[~tr.valid] == 0) and np.all(tr.scores[~tr.valid] == 0)
        assert tr.valid.tolist() == [is_valid(move(vp, k), CFG.viewsphere) for k in range(8)]


def test_north_and_the_upper_diagonals_are_valid_from_every_valid_viewpoint():
    """Why an all-zero score (2-D: N; 3-D: NE) never asks for an invalid move."""
    for polar in np.linspace(0, 85, 35):
        for az in (0, 45, 180, 300):
            vp = Viewpoint(az, polar)
            assert all(is_valid(move(vp, d), CFG.viewsphere) for d in (N, NE, NW))


def test_nothing_to_see_still_gives_a_valid_move(prism):
    bare = SimpleNamespace(object_points=prism.state.object_points, unexplored_points=np.zeros((0, 3)),
                           table_height=prism.state.table_height, config=CFG)
    vp = Viewpoint(180, 80)  # S, SE, SW invalid
    assert Heuristic2D().choose(bare, [vp]) == N
    h3 = Heuristic3D()
    assert is_valid(move(vp, h3.choose(bare, [vp])), CFG.viewsphere)
    assert h3.last.lookahead and h3.last.scores.tolist() == [100 if ok else 0 for ok in h3.last.valid]
    assert InfoGain().choose(bare, [vp]) == INFOGAIN_VIEWPOINTS[0]


def test_look_ahead_threshold(prism):
    never = Heuristic3D(threshold=0.0)
    never.choose(prism.state, [START])
    assert not never.last.lookahead and np.array_equal(never.last.raw, never.last.raw_step)
    always = Heuristic3D(threshold=1e9)
    always.choose(prism.state, [START])
    tr = always.last
    assert tr.lookahead and np.all(tr.raw >= tr.raw_step) and np.any(tr.raw > tr.raw_step)
    # the rule: look ahead iff max visible * stride < int(0.15 * object points)
    default = Heuristic3D()
    default.choose(prism.state, [START])
    t = default.last
    assert t.lookahead == (t.raw_step.max() * t.stride < int(0.15 * len(prism.state.object_points)))


@pytest.mark.parametrize("name", ["heuristic2d", "heuristic3d", "infogain"])
def test_decisions_are_deterministic(prism, name):
    a = make_policy(name, CFG)
    b = make_policy(name, CFG)
    b.reset(123)
    first = a.choose(prism.state, [START])
    assert a.choose(prism.state, [START]) == first == b.choose(prism.state, [START])
    assert np.array_equal(a.last.raw, b.last.raw)
    assert a.name == name


def test_policies_need_a_path(prism):
    from avlib.policies import PolicyError

    for name in ("heuristic2d", "heuristic3d"):  # infogain jumps between fixed views: no path needed
        with pytest.raises(PolicyError, match="path"):
            make_policy(name).choose(prism.state, [])
