"""Grasp synthesis (docs/method.md M3): hand-made clouds, the comparator, the contact-patch test,
the collision boxes, rendered prisms against their true geometry, and the 12 YCB benchmark objects."""
from __future__ import annotations

import math
from dataclasses import FrozenInstanceError, dataclass
from functools import cmp_to_key

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError, cKDTree

from avlib.geometry import Viewpoint, move, transform_points
from avlib.grasp.collision import (
    CollisionCloud,
    GripperChecker,
    base_frames,
    basic_finger_boxes,
    gripper_model_boxes,
    hand_pose,
)
from avlib.grasp.patch import PatchParams, patch_ok
from avlib.grasp.synthesis import (
    ORIGINAL_PITCHES_DEG,
    Candidate,
    Grasp,
    GraspConfig,
    compare_candidates,
    contact_normals,
    grasp_before,
    gripper_boxes,
    points_in_gripper,
    sort_candidates,
    synthesize,
)
from avlib.perception.capture import capture
from avlib.perception.normals import normals_and_curvature, orient_normals, tangent_frames
from avlib.sim.objects import PAPER12
from avlib.sim.scene import Scene

V = 0.0075
TABLE_Z = 0.125
CENTRE = (0.45, 0.0)
START = Viewpoint(180.0, 180.0 / 7.0)
ALL_AROUND = [START] + [Viewpoint(a, 45.0) for a in range(0, 360, 45)] + [Viewpoint(0.0, 0.0)]


@dataclass
class Cloud:
    """A hand-made GraspInput."""

    object_points: np.ndarray
    unexplored_points: np.ndarray
    table_height: float = TABLE_Z


def box_surface(size, centre=CENTRE, z0=TABLE_Z, sp=V) -> np.ndarray:
    """Points on all six faces of an axis-aligned box standing on z0, on a grid of spacing sp."""
    size = np.asarray(size, float)
    axes = [np.linspace(-s / 2, s / 2, int(round(s / sp)) + 1) for s in size]
    pts = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        A, B = np.meshgrid(axes[i], axes[j], indexing="ij")
        for s in (-size[k] / 2, size[k] / 2):
            p = np.zeros((A.size, 3))
            p[:, i], p[:, j], p[:, k] = A.ravel(), B.ravel(), s
            pts.append(p)
    P = np.unique(np.round(np.concatenate(pts), 9), axis=0)
    return P + [centre[0], centre[1], z0 + size[2] / 2]


def table_layers(centre=CENTRE, half=0.3, sp=V) -> np.ndarray:
    """The two always-kept lattice layers under the table top (z = 0.115 and 0.1225)."""
    g = np.arange(-half, half + 1e-9, sp)
    X, Y = np.meshgrid(g + centre[0], g + centre[1], indexing="ij")
    return np.concatenate([np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1) for z in (0.115, 0.1225)])


def lattice_block(lo, hi, sp=V) -> np.ndarray:
    axes = [np.arange(lo[k], hi[k] + 1e-9, sp) for k in range(3)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g], 1)


def cube_cloud(side, unexplored=None) -> Cloud:
    U = table_layers() if unexplored is None else np.concatenate([table_layers(), unexplored])
    return Cloud(box_surface((side, side, side)), U)


def fused_collision_points(cloud) -> np.ndarray:
    return np.concatenate([cloud.object_points, cloud.unexplored_points])


def assert_collision_free(g: Grasp, points: np.ndarray, cfg: GraspConfig = GraspConfig()):
    counts = points_in_gripper(g, points, cfg, include_basic=True)
    allowed = {"right_finger": cfg.finger_allowance, "left_finger": cfg.finger_allowance}
    for name, n in counts.items():
        assert n <= allowed.get(name, 0), (name, n)


# ---------------------------------------------------------------------------------------------------------
# hand-made cubes


def test_config_defaults_are_the_papers():
    cfg = GraspConfig()
    assert (cfg.voxel, cfg.k_normals, cfg.max_width, cfg.min_quality) == (0.0075, 10, 0.08, 150.0)
    assert cfg.curvature_filter and cfg.patch_filter and cfg.thin_candidates
    assert cfg.curvature_factor == 2.0 and cfg.min_height == 0.01 and cfg.finger_allowance == 5
    assert cfg.patch_min_radius == pytest.approx(0.026 / 1.9) and cfg.patch_disc_radius == 0.018
    assert cfg.finger_z_offset == 0.0584 and cfg.standoff == pytest.approx(0.1031)
    assert cfg.approach_pitches_deg == (-90.0, -67.5, -112.5, -45.0, -135.0, -22.5, -157.5)
    assert ORIGINAL_PITCHES_DEG == (-90.0, -68.0, -122.0, -45.0, -135.0, -22.0, -157.0)
    assert cfg.normal_orientation == "outward" and not cfg.check_reachability
    with pytest.raises(FrozenInstanceError):
        cfg.max_width = 0.1  # type: ignore[misc]


def test_cube_6cm_is_grasped_across_two_opposite_faces():
    cloud = cube_cloud(0.06)
    info = {}
    g = synthesize(cloud, info=info)
    assert g is not None
    assert g.quality >= 170
    assert g.width == pytest.approx(0.06 + V, abs=1e-9)
    d = np.abs(g.contacts[0] - g.contacts[1])
    axis = int(np.argmax(d))
    assert axis in (0, 1) and d[axis] == pytest.approx(0.06, abs=1e-9) and np.delete(d, axis).max() < 1e-9
    assert set(np.round(g.contacts[:, axis] - CENTRE[axis], 6)) == {-0.03, 0.03}
    assert g.centre[2] >= TABLE_Z + 0.01 and np.allclose(g.centre, g.contacts.mean(0))
    assert 0 <= g.rank < g.n_candidates == info["n_candidates"] and info["n_pairs"] > 0
    assert_collision_free(g, fused_collision_points(cloud))


@pytest.mark.parametrize("side", [0.10, 0.12])
def test_cube_wider_than_the_8cm_gripper_gives_no_pair(side):
    """Opposite faces 10 or 12 cm apart do not fit between the fingers (at most 8 cm open); flat faces are fine,
    they are just too far apart."""
    info = {}
    assert synthesize(cube_cloud(side), info=info) is None
    assert info["n_pairs"] == 0 and info["n_usable"] > 0


def test_cube_just_under_the_gripper_width_is_grasped():
    """7 cm + one voxel = 7.75 cm <= 8 cm: the face pair fits (the control of the test above)."""
    info = {}
    g = synthesize(cube_cloud(0.07), info=info)
    assert g is not None and info["n_pairs"] > 0 and g.width == pytest.approx(0.07 + V, abs=1e-9)
    assert g.width <= 0.08


def trapezoid_prism_surface(bottom_width, height, length, tilt_deg, sp=V, centre=CENTRE, z0=TABLE_Z):
    """Points (grid of spacing ~sp) on a prism standing on z0 whose cross-section in the xz plane is an isosceles
    trapezoid: bottom width `bottom_width`, sides leaning inwards by `tilt_deg` from vertical; it extends
    `length` along y. The two slanted sides, the top and the two end caps; no bottom (it is on the table)."""
    t = math.tan(math.radians(tilt_deg))
    half_w = lambda z: bottom_width / 2 - z * t  # noqa: E731
    zs = np.linspace(0.0, height, int(round(height / math.cos(math.radians(tilt_deg)) / sp)) + 1)
    ys = np.linspace(-length / 2, length / 2, int(round(length / sp)) + 1)
    Z, Y = np.meshgrid(zs, ys, indexing="ij")
    sides = [np.stack([s * half_w(Z.ravel()), Y.ravel(), Z.ravel()], 1) for s in (-1.0, 1.0)]
    top_w = 2 * half_w(height)
    xs = np.linspace(-top_w / 2, top_w / 2, max(2, int(round(top_w / sp)) + 1))
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    top = np.stack([X.ravel(), Y.ravel(), np.full(X.size, height)], 1)
    caps = []
    for z in np.arange(0.0, height + 1e-12, sp):
        xs = np.linspace(-half_w(z), half_w(z), int(round(2 * half_w(z) / sp)) + 1)
        caps += [np.stack([xs, np.full(len(xs), y), np.full(len(xs), z)], 1) for y in (-length / 2, length / 2)]
    P = np.unique(np.round(np.concatenate(sides + [top] + caps), 9), axis=0)
    return P + [centre[0], centre[1], z0]


def test_faces_45_deg_from_parallel_give_no_pair_of_quality_150():
    """Quality = 180 - (A + B), A and B the angles between the contact line and the two normals. The slanted sides
    of this trapezoidal prism (each leaning 22.5 deg) have normals 45 deg from antiparallel, so every pair across
    them has A + B >= 45: quality <= 135 < 150. Every other pair is worse or wider than the gripper (top and end
    caps 9 and 10 cm from their opposite faces, perpendicular faces). So: no pair, no grasp."""
    cloud = Cloud(trapezoid_prism_surface(0.10, 0.09, 0.10, 22.5), table_layers())
    info = {}
    assert synthesize(cloud, info=info) is None
    assert info["n_pairs"] == 0 and info["n_usable"] > 0
    # control: the best pairs across the sides are there, at quality 135
    info = {}
    g = synthesize(cloud, GraspConfig(min_quality=130.0), info=info)
    assert info["n_pairs"] > 0 and g is not None and g.quality == pytest.approx(135.0, abs=1e-6)


def box_edge_points(P, size, centre=CENTRE, z0=TABLE_Z) -> np.ndarray:
    """Mask of the points of box_surface(size) on an edge (on two or three faces)."""
    c = np.array([centre[0], centre[1], z0 + size[2] / 2])
    return (np.abs(np.abs(P - c) - np.asarray(size) / 2) < 1e-9).sum(axis=1) >= 2


def candidate_contact_points(cloud, cfg) -> np.ndarray:
    """The cloud points used as contacts by every (candidate, pitch) that passes the collision check: pairs touch
    two points, a single-point ("thin") candidate is centred on one."""
    offered: list[Grasp] = []
    synthesize(cloud, cfg, accept=lambda g: offered.append(g) or False)
    pts = [p for g in offered for p in ([g.centre] if g.is_thin else list(g.contacts))]
    dist, idx = cKDTree(cloud.object_points).query(np.asarray(pts).reshape(-1, 3))
    assert np.all(dist < 1e-9)
    return idx


def test_no_contact_on_a_sharp_edge():
    """On a 7.5 x 6 x 12 cm box every edge point is sharp (curvature above twice the mean curvature of the
    cloud): the curvature filter keeps them all out of the candidates. The patch test (which would reject edges
    too) is off, so the curvature filter alone decides; the control without it finds edge contacts."""
    size = (0.075, 0.06, 0.12)
    cloud = Cloud(box_surface(size), table_layers())
    edge = box_edge_points(cloud.object_points, size)
    _, curv = normals_and_curvature(cloud.object_points, 10)
    assert edge.sum() > 100 and np.all(curv[edge] > 2 * curv.mean())
    used = candidate_contact_points(cloud, GraspConfig(patch_filter=False))
    assert len(used) > 0
    assert not edge[used].any(), f"{np.count_nonzero(edge[used])} of {len(used)} contacts on an edge"
    assert edge[candidate_contact_points(cloud, GraspConfig(patch_filter=False, curvature_filter=False))].any()


def test_unexplored_block_beside_a_face_blocks_that_face_pair():
    free = synthesize(cube_cloud(0.06))
    axis = int(np.argmax(np.abs(free.contacts[0] - free.contacts[1])))
    other = 1 - axis
    # an unexplored slab 7.5-37.5 mm beyond the +face of the axis the free grasp used
    lo = np.array([CENTRE[0] - 0.05, CENTRE[1] - 0.05, TABLE_Z])
    hi = np.array([CENTRE[0] + 0.05, CENTRE[1] + 0.05, TABLE_Z + 0.08])
    c = CENTRE[axis]
    lo[axis], hi[axis] = c + 0.03 + V, c + 0.03 + 5 * V
    block = lattice_block(lo, hi)
    cloud = cube_cloud(0.06, block)
    g = synthesize(cloud)
    assert g is not None
    d = np.abs(g.contacts[0] - g.contacts[1])
    assert d[other] == pytest.approx(0.06, abs=1e-9) and d[axis] < 1e-9
    assert_collision_free(g, fused_collision_points(cloud))
    # block the other pair too and fill the solid's inside (as fusion would): nothing is left
    lo2, hi2 = lo.copy(), hi.copy()
    lo2[axis], hi2[axis] = CENTRE[axis] - 0.05, CENTRE[axis] + 0.05
    lo2[other], hi2[other] = CENTRE[other] + 0.03 + V, CENTRE[other] + 0.03 + 5 * V
    inside = lattice_block([CENTRE[0] - 0.026, CENTRE[1] - 0.026, TABLE_Z + 0.004],
                           [CENTRE[0] + 0.026, CENTRE[1] + 0.026, TABLE_Z + 0.056])
    assert synthesize(cube_cloud(0.06, np.concatenate([block, lattice_block(lo2, hi2), inside]))) is None


def test_every_no_grasp_names_the_stage_that_removed_the_last_candidate():
    from avlib.grasp.synthesis import FUNNEL_STAGES

    def stage(cloud, cfg=GraspConfig(), accept=None):
        info = {}
        g = synthesize(cloud, cfg, accept=accept, info=info)
        assert info["stage"] in FUNNEL_STAGES + ("chosen",)
        assert (g is not None) == (info["stage"] == "chosen")
        return info["stage"], info

    assert stage(cube_cloud(0.06))[0] == "chosen"
    assert stage(Cloud(np.zeros((0, 3)), table_layers()))[0] == "points"
    assert stage(cube_cloud(0.06), GraspConfig(min_height=0.2))[0] == "height_curvature"  # above the cube's top
    assert stage(cube_cloud(0.06), GraspConfig(patch_min_radius=0.05))[0] == "contact_patch"  # 5 cm pads: none fits
    st, info = stage(cube_cloud(0.12), GraspConfig(thin_candidates=False))  # faces 12 cm apart, no thin candidates
    assert st == "pairs" and info["n_usable"] > 0 and info["n_candidates"] == 0
    # a cube buried in unexplored space (as before any view): every candidate collides
    buried = lattice_block([CENTRE[0] - 0.1, CENTRE[1] - 0.1, TABLE_Z], [CENTRE[0] + 0.1, CENTRE[1] + 0.1, TABLE_Z + 0.15])
    st, info = stage(cube_cloud(0.06, buried))
    assert info["n_candidates"] > 0 and info["n_axis_blocked"] + info["n_gripper_blocked"] == info["n_frame_ok"]
    # every candidate's axis-check boxes (25 mm cubes beside the contacts) lie in the unexplored block: each one is
    # removed there, in the documented order, whatever the faster pre-tests saw first
    assert st == "axis_boxes" and info["n_axis_blocked"] == info["n_frame_ok"]
    st, info = stage(cube_cloud(0.06), accept=lambda g: False)
    assert st == "accept" and info["n_rejected"] > 0


def test_hand_pose_conventions():
    g = synthesize(cube_cloud(0.06))
    T = g.hand_pose
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
    closing = (g.contacts[0] - g.contacts[1]) / np.linalg.norm(g.contacts[0] - g.contacts[1])
    assert abs(abs(R[:, 1] @ closing) - 1) < 1e-12  # y = closing axis
    assert np.allclose(T[:3, 3] + 0.1031 * R[:, 2], g.centre, atol=1e-12)  # origin 0.1031 m behind the centre
    assert np.allclose(g.approach, R[:, 2])
    # the base frame (alpha = 0) points away from the robot, x up; the pitch rotates about y
    Rb, ok = base_frames(g.contacts[:1], g.contacts[1:])
    assert ok[0] and Rb[0][0, 2] >= 0 and Rb[0][2, 0] >= 0
    assert np.allclose(hand_pose(Rb[0], g.centre, g.approach_pitch_deg, 0.1031), T, atol=1e-12)
    top_down = hand_pose(Rb[0], g.centre, -90.0, 0.1031)
    assert np.allclose(top_down[:3, 2], [0, 0, -1], atol=1e-12)  # -90 deg: straight down


def test_to_json_and_gripper_boxes():
    g = synthesize(cube_cloud(0.06))
    js = g.to_json()
    assert set(js) == {"contacts", "width", "quality", "hand_pose", "approach_pitch_deg", "n_candidates", "rank",
                       "centre"}
    assert np.shape(js["contacts"]) == (2, 3) and np.shape(js["hand_pose"]) == (4, 4) and len(js["centre"]) == 3
    assert all(type(js[k]) is float for k in ("width", "quality", "approach_pitch_deg"))
    assert type(js["n_candidates"]) is int and type(js["rank"]) is int
    boxes = gripper_boxes(g)
    assert [b[0] for b in boxes] == ["camera", "right_finger", "left_finger", "hand"]
    assert all(np.allclose(T, g.hand_pose) and np.all(lo < hi) for _, T, lo, hi in boxes)
    basic = gripper_boxes(g, include_basic=True)[4:]
    assert [b[0] for b in basic] == ["basic_left_finger", "basic_right_finger"]
    # the axis-check boxes sit at pitch 0: their frame's z is horizontal
    assert all(abs(T[2, 2]) < 1e-12 for _, T, _, _ in basic)


def test_accept_hook_is_consulted_before_accepting():
    cloud = cube_cloud(0.06)
    first = synthesize(cloud)
    seen: list[Grasp] = []
    assert synthesize(cloud, accept=lambda g: seen.append(g) or False) is None
    assert len(seen) > 1 and seen[0].rank == first.rank
    assert np.allclose(seen[0].hand_pose, first.hand_pose)
    second = synthesize(cloud, accept=lambda g: not (g.rank == first.rank
                                                     and g.approach_pitch_deg == first.approach_pitch_deg))
    assert second is not None and (second.rank, second.approach_pitch_deg) != (first.rank, first.approach_pitch_deg)
    assert_collision_free(second, fused_collision_points(cloud))


def test_degenerate_inputs():
    assert synthesize(Cloud(np.zeros((0, 3)), table_layers())) is None
    assert synthesize(Cloud(box_surface((0.06, 0.06, 0.06))[:4], np.zeros((0, 3)))) is None
    g = synthesize(Cloud(box_surface((0.06, 0.06, 0.06)), np.zeros((0, 3))))  # nothing to collide with
    assert g is not None and g.rank == 0


# ---------------------------------------------------------------------------------------------------------
# comparator (Algorithm 2 / 3.5)


def C(L, z, d, q, i=-1):
    return Candidate(L, z, d, q, i)


@pytest.mark.parametrize("a, b, a_first, b_first", [
    # |dL| > 1 cm: smaller line distance first, whatever the rest
    (C(0.000, 0.10, 0.05, 150), C(0.020, 0.30, 0.00, 180), True, False),
    (C(0.030, 0.10, 0.05, 150), C(0.015, 0.10, 0.05, 150), False, True),
    # |dL| <= 1 cm (boundary included), |dz| > 6 cm: higher grasp centre first
    (C(0.000, 0.13, 0.00, 180), C(0.010, 0.20, 0.05, 150), False, True),
    (C(0.004, 0.25, 0.09, 150), C(0.000, 0.18, 0.00, 180), True, False),
    # |dL| <= 1 cm, |dz| <= 6 cm (boundary included), |dd| > 1 cm: closer to the centroid first
    (C(0.000, 0.15, 0.030, 150), C(0.005, 0.21, 0.015, 180), False, True),
    (C(0.000, 0.15, 0.010, 151), C(0.001, 0.14, 0.025, 179), True, False),
    # everything within tolerance (dd = 1 cm included): higher quality first
    (C(0.000, 0.15, 0.010, 170), C(0.010, 0.20, 0.020, 160), True, False),
    (C(0.000, 0.15, 0.010, 160), C(0.005, 0.15, 0.012, 175), False, True),
    # a full tie: neither goes first
    (C(0.000, 0.15, 0.010, 170), C(0.005, 0.16, 0.012, 170), False, False),
])
def test_comparator_branches(a, b, a_first, b_first):
    assert grasp_before(a, b) is a_first and grasp_before(b, a) is b_first
    assert compare_candidates(a, b) == (-1 if a_first else (1 if b_first else 0))


def test_comparator_is_not_a_strict_weak_order():
    """Why the sort goes through cmp_to_key: 'incomparable' is not transitive under the tolerances."""
    a, b, c = C(0.000, 0.10, 0.0, 160), C(0.008, 0.10, 0.0, 170), C(0.016, 0.10, 0.0, 180)
    assert grasp_before(b, a) and grasp_before(c, b)  # quality decides within 1 cm ...
    assert grasp_before(a, c)  # ... but a and c are 1.6 cm apart: line distance decides: a cycle


def test_sort_orders_by_quality_when_the_geometry_ties():
    q = np.array([155.0, 171.0, 160.0, 179.0, 150.0])
    order = sort_candidates(np.zeros(5), np.full(5, 0.15), np.zeros(5), q)
    assert q[order].tolist() == sorted(q, reverse=True)


@settings(max_examples=40)
@given(st.lists(st.tuples(st.floats(0, 0.05), st.floats(0.13, 0.35), st.floats(0, 0.08), st.floats(150, 180)),
                min_size=2, max_size=120))
def test_sort_is_a_comparator_sort(rows):
    L, z, d, q = (np.array(c) for c in zip(*rows))
    order = sort_candidates(L, z, d, q)
    assert sorted(order.tolist()) == list(range(len(rows)))
    cands = [Candidate(L[i], z[i], d[i], q[i], int(i)) for i in order]
    again = sorted(cands, key=cmp_to_key(compare_candidates))
    assert [c.index for c in again] == order.tolist()  # CPython's sort leaves it as it is
    assert not any(grasp_before(cands[k + 1], cands[k]) for k in range(len(cands) - 1))


# ---------------------------------------------------------------------------------------------------------
# normals (3.1)


def sphere_surface(radius=0.04, centre=(0.45, 0.0, 0.2), sp=V) -> np.ndarray:
    """Voxel centroids (spacing sp) of a dense sampling of a sphere surface."""
    rng = np.random.default_rng(3)
    u = rng.normal(size=(200000, 3))
    p = radius * u / np.linalg.norm(u, axis=1, keepdims=True)
    keys, inv = np.unique(np.floor(p / sp).astype(int), axis=0, return_inverse=True)
    s = np.zeros((len(keys), 3))
    np.add.at(s, inv.ravel(), p)
    return s / np.bincount(inv.ravel())[:, None] + centre


def test_normals_of_a_sphere_point_outward_and_are_accurate():
    c = np.array([0.45, 0.0, 0.2])
    P = sphere_surface(centre=c)
    n, curv, centroid = contact_normals(Cloud(P, table_layers()))
    radial = (P - c) / np.linalg.norm(P - c, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", n, radial)
    assert np.all(cos > 0)  # outward, every one
    assert np.median(cos) > math.cos(math.radians(5))
    assert np.allclose(np.linalg.norm(n, axis=1), 1)
    assert np.all((curv >= 0) & (curv <= 1 / 3 + 1e-9))
    assert np.linalg.norm(centroid - c) < 0.002


def test_normals_of_a_box_point_outward():
    P = box_surface((0.06, 0.05, 0.04))
    n, curv, centroid = contact_normals(Cloud(P, table_layers()))
    c = np.array([CENTRE[0], CENTRE[1], TABLE_Z + 0.02])
    assert np.all(np.einsum("ij,ij->i", n, P - c) > 0)
    # on a face (away from edges) the normal is the face normal and the curvature ~0
    face = (np.abs(P[:, 0] - CENTRE[0] - 0.03) < 1e-9) & (np.abs(P[:, 1]) < 0.015) & (
        np.abs(P[:, 2] - c[2]) < 0.01)
    assert face.sum() >= 3 and np.allclose(n[face], [1, 0, 0], atol=1e-9) and np.all(curv[face] < 1e-12)


def test_orientation_follows_the_unexplored_inside_not_the_centroid():
    """The visibility evidence (unexplored behind the surface, explored in front) decides before the
    centroid fallback: a wrong centroid cannot flip normals of a surface with an unexplored inside."""
    P = box_surface((0.06, 0.06, 0.06))
    inside = lattice_block([CENTRE[0] - 0.026, CENTRE[1] - 0.026, TABLE_Z + 0.004],
                           [CENTRE[0] + 0.026, CENTRE[1] + 0.026, TABLE_Z + 0.056])
    n0, _, _ = contact_normals(Cloud(P, table_layers()))
    n_unoriented = n0 * np.where(np.arange(len(P)) % 2 == 0, 1.0, -1.0)[:, None]  # scramble the signs
    far_away = np.array([2.0, 2.0, 2.0])  # a misleading centroid
    out = orient_normals(P, n_unoriented, far_away, cKDTree(inside), V)
    c = np.array([CENTRE[0], CENTRE[1], TABLE_Z + 0.03])
    faces = np.abs(P - c).max(axis=1) > 0.029
    mid = faces & (np.sort(np.abs(P - c), axis=1)[:, 1] < 0.02)  # not on an edge
    assert np.all(np.einsum("ij,ij->i", out[mid], P[mid] - c) > 0)


# ---------------------------------------------------------------------------------------------------------
# contact patch (3.3 step 2)


def flat_patch_cloud(half_width, length=0.12, sp=0.001, end=None):
    """A flat strip (z = const, normal +z) of the given half width along y, centred at the origin; `end`
    cuts the strip at x = end."""
    xs = np.arange(-length / 2, length / 2 + 1e-12, sp)
    if end is not None:
        xs = np.append(xs[xs < end - 1e-12], end)  # the strip ends exactly at x = end
    pos = np.arange(0.0, half_width - 1e-12, sp)
    pos = np.append(pos, half_width)  # the edge of the strip exactly at +-half_width
    ys = np.concatenate([-pos[:0:-1], pos])
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    return P, np.tile([0.0, 0.0, 1.0], (len(P), 1))


def patch_at_origin(P, N, params=PatchParams()):
    i = int(np.argmin(np.linalg.norm(P, axis=1)))
    assert np.linalg.norm(P[i]) < 1e-9
    return bool(patch_ok(P, N, np.array([i]), params)[0])


def test_patch_needs_an_inscribed_circle_of_13_68_mm():
    r = 0.026 / 1.9
    assert patch_at_origin(*flat_patch_cloud(r + 0.0002))
    assert not patch_at_origin(*flat_patch_cloud(r - 0.0002))


def test_patch_circle_must_lie_within_18_mm_of_the_point():
    """Near the end of a wide strip the circle may shift 18 - 13.68 = 4.32 mm away from the end, no more."""
    slack = 0.018 - 0.026 / 1.9
    reach = 0.026 / 1.9 - slack  # 9.36 mm
    assert patch_at_origin(*flat_patch_cloud(0.03, end=reach + 0.0003))
    assert not patch_at_origin(*flat_patch_cloud(0.03, end=reach - 0.0003))
    assert not patch_at_origin(*flat_patch_cloud(0.03, end=0.0))  # on the boundary


def reference_patch(P, n, i, pp=PatchParams()):
    """Straightforward reference: scipy ConvexHull of the box neighbours + linprog for the largest circle
    inside the hull whose centre is within disc - r of the point (disc as an inscribed 360-gon)."""
    ey, ez = tangent_frames(n[i:i + 1])
    d = P - P[i]
    x, y, z = d @ n[i], d @ ey[0], d @ ez[0]
    m = (np.abs(x) <= pp.half_thickness) & (np.abs(y) <= pp.half_size) & (np.abs(z) <= pp.half_size)
    Q = np.stack([y[m], z[m]], 1)
    try:
        h = ConvexHull(Q)
    except (QhullError, ValueError):
        return False
    s = pp.disc_radius - pp.min_radius
    th = np.arange(360) * 2 * np.pi / 360
    A = np.concatenate([np.column_stack([h.equations[:, :2], np.ones(len(h.equations))]),
                        np.column_stack([np.cos(th), np.sin(th), np.zeros(360)])])
    b = np.concatenate([-h.equations[:, 2], np.full(360, s * math.cos(np.pi / 360))])
    res = linprog([0, 0, -1], A_ub=A, b_ub=b, bounds=[(None, None)] * 3, method="highs")
    return res.status == 0 and -res.fun >= pp.min_radius - 1e-9


def test_fast_patch_test_matches_the_reference_on_curved_and_noisy_clouds():
    rng = np.random.default_rng(7)
    clouds = []
    # a cylinder of radius 33 mm (borderline: the 5 mm slab leaves a ~36 mm wide strip) ...
    t = np.arange(0, 2 * np.pi, V / 0.033)
    zz = np.arange(0, 0.1, V)
    T, Z = np.meshgrid(t, zz)
    clouds.append(np.stack([0.033 * np.cos(T).ravel(), 0.033 * np.sin(T).ravel(), Z.ravel()], 1))
    # ... a noisy box with faces of 25, 40 and 60 mm, and a sphere of radius 4 cm
    box = box_surface((0.025, 0.04, 0.06))
    clouds.append(box + rng.normal(0, 0.0007, box.shape))
    clouds.append(sphere_surface(0.04))
    agree = total = 0
    for P in clouds:
        n, _, _ = contact_normals(Cloud(P, np.zeros((0, 3))))
        idx = np.arange(len(P)) if len(P) <= 200 else np.sort(rng.choice(len(P), 200, replace=False))
        fast = patch_ok(P, n, idx, PatchParams())
        ref = np.array([reference_patch(P, n, i) for i in idx])
        assert not np.any(fast & ~ref)  # never accepts what the reference rejects
        agree += int(np.sum(fast == ref))
        total += len(idx)
        assert 0 < ref.sum() < len(idx) or P is clouds[2]  # both outcomes occur
    assert agree / total >= 0.995


# ---------------------------------------------------------------------------------------------------------
# collision boxes (3.7)

SPEC_BOXES = {  # hand frame bounds from docs/method.md M3.7, w = width
    "camera": (lambda w: ((0.0175, -0.045, 0.045), (0.0475, 0.045, 0.075)), 0),
    "right_finger": (lambda w: ((-0.0105, -w / 2 - 0.02635, 0.0585), (0.0105, -w / 2 + 0.00008, 0.1123)), 5),
    "left_finger": (lambda w: ((-0.0105, w / 2 - 0.00008, 0.0585), (0.0105, w / 2 + 0.02635, 0.1123)), 5),
    "hand": (lambda w: ((-0.03152, -0.10395, -0.02595), (0.03153, 0.10057, 0.066)), 0),
    "basic_left_finger": (lambda w: ((-0.0125, w / 2, 0.0906), (0.0125, w / 2 + 0.025, 0.1156)), 0),
    "basic_right_finger": (lambda w: ((-0.0125, -w / 2 - 0.025, 0.0906), (0.0125, -w / 2, 0.1156)), 0),
}


def all_boxes(w, cfg=GraspConfig()):
    return list(gripper_model_boxes(w, cfg.finger_z_offset, cfg.finger_allowance)) + list(
        basic_finger_boxes(w, cfg.standoff))


@pytest.mark.parametrize("w", [0.0075, 0.05])
def test_boxes_are_the_specified_ones(w):
    for b in all_boxes(w):
        (lo, hi), allowed = SPEC_BOXES[b.name][0](w), SPEC_BOXES[b.name][1]
        assert np.allclose(b.lo, lo, atol=1e-12) and np.allclose(b.hi, hi, atol=1e-12) and b.allowed == allowed


def random_pose(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, rng.uniform([0.3, -0.1, 0.13], [0.6, 0.1, 0.3])
    return T


@pytest.mark.parametrize("name", list(SPEC_BOXES))
def test_each_box_rejects_a_point_just_inside_and_accepts_one_just_outside(name):
    rng = np.random.default_rng(list(SPEC_BOXES).index(name))
    w = 0.05
    box = next(b for b in all_boxes(w) if b.name == name)
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    T = random_pose(rng)
    eps = 1e-5
    n = box.allowed + 1  # a finger box may hold 5 points: use one more than allowed
    for axis in range(3):
        for side, bound in ((-1, lo[axis]), (1, hi[axis])):
            p = (lo + hi) / 2
            p[axis] = bound - side * eps  # just inside this face
            q = p.copy()
            q[axis] = bound + side * eps  # just outside it
            for local, inside in ((p, True), (q, False)):
                pts = transform_points(T, local + rng.normal(0, 1e-9, (n, 3)))
                assert np.all(box.contains(transform_points(np.linalg.inv(T), pts)) == inside)
                assert CollisionCloud(pts).box_collides(T, box) is inside
                assert CollisionCloud(pts, low_z=10.0).box_collides(T, box) is inside  # as table points
                if inside and box.allowed:
                    assert not CollisionCloud(pts[:box.allowed]).box_collides(T, box)  # exactly the allowance


def brute_force_free(points, p1, p2, w, cfg=GraspConfig()):
    """All (pitch) at which the candidate is free, by transforming every point into every box's frame."""
    Rb, ok = base_frames(p1[None], p2[None])
    if not ok[0]:
        return []
    c = (p1 + p2) / 2
    T0 = hand_pose(Rb[0], c, 0.0, cfg.standoff)

    def count(T, b):
        return int(np.count_nonzero(b.contains(transform_points(np.linalg.inv(T), points))))

    if any(count(T0, b) > b.allowed for b in basic_finger_boxes(w, cfg.standoff)):
        return []
    out = []
    for a in cfg.approach_pitches_deg:
        T = hand_pose(Rb[0], c, a, cfg.standoff)
        if all(count(T, b) <= b.allowed for b in gripper_model_boxes(w, cfg.finger_z_offset, cfg.finger_allowance)):
            out.append(a)
    return out


@pytest.fixture(scope="module")
def prism_one_and_three_views():
    with Scene("prism_6x6x6", yaw_deg=30.0) as scene:
        pts, _ = trimesh.sample.sample_surface(scene.mesh, 20000, seed=0)
        true_surface = transform_points(scene.object_pose, pts)
        states = {"start": capture(scene, [START]).state}
        for name, dirs in (("E", ["E"]), ("NN", ["N", "N"]), ("S", ["S"])):
            vps = [START]
            for d in dirs:
                vps.append(move(vps[-1], d))
            states[name] = capture(scene, vps).state
        yield states, true_surface


def test_fast_collision_checker_matches_brute_force(prism_one_and_three_views):
    """The batched checker (inscribed-ball pre-rejection, witness points, open3d crops) gives exactly the
    brute-force verdicts, on a one-view state (mostly collisions) and a three-view state."""
    states, _ = prism_one_and_three_views
    cfg = GraspConfig()
    rng = np.random.default_rng(11)
    for key in ("start", "NN"):
        s = states[key]
        P, U = s.object_points, s.unexplored_points
        cloud = np.concatenate([U, P])
        i = rng.choice(len(P), 60)
        j = rng.choice(len(P), 60)
        keep = np.linalg.norm(P[i] - P[j], axis=1) > 0.01
        p1, p2 = P[i[keep]], P[j[keep]]
        # add the opposite-face pairs too, which often pass
        n, _, _ = contact_normals(s)
        p1 = np.concatenate([p1, P[:40] + 0.5 * V * n[:40]])
        p2 = np.concatenate([p2, P[:40] - 0.5 * V * n[:40]])
        w = np.linalg.norm(p1 - p2, axis=1) + V
        R, ok = base_frames(p1, p2)
        checker = GripperChecker(cloud, cfg.standoff, cfg.finger_z_offset, cfg.finger_allowance,
                                 cfg.approach_pitches_deg, s.table_height)
        fast = {}
        for k, a, T in checker.iter_free(R, (p1 + p2) / 2, w, np.flatnonzero(ok), first_batch=4):
            fast.setdefault(k, []).append(a)
            assert np.allclose(T, hand_pose(R[k], (p1[k] + p2[k]) / 2, a, cfg.standoff))
        for k in range(len(p1)):
            assert fast.get(k, []) == brute_force_free(cloud, p1[k], p2[k], w[k]), k


# ---------------------------------------------------------------------------------------------------------
# rendered prisms: the unexplored region keeps the fingers out of the unseen object


def test_one_view_grasps_never_enter_the_true_object(prism_one_and_three_views):
    states, true_surface = prism_one_and_three_views
    found = 0
    for key, s in states.items():
        g = synthesize(s)
        if key == "start":
            # from the start view alone the hidden faces are unexplored: no grasp
            assert g is None
        if g is not None:
            found += 1
            counts = points_in_gripper(g, true_surface)
            assert all(n == 0 for n in counts.values()), (key, counts)
            assert_collision_free(g, fused_collision_points(s))
    assert found >= 2
    # control: drop the unexplored points above the table and the same start view "finds" a grasp whose
    # finger goes into the (unseen) prism
    s = states["start"]
    table_only = Cloud(s.object_points, s.unexplored_points[s.unexplored_points[:, 2] < s.table_height],
                       s.table_height)
    g = synthesize(table_only)
    assert g is not None
    assert max(points_in_gripper(g, true_surface).values()) > 50


# ---------------------------------------------------------------------------------------------------------
# YCB benchmark objects


@pytest.mark.slow
def test_every_benchmark_object_is_graspable_from_views_all_around(ycb_root):
    """Ring at polar 45 + top + start. The toy airplane is the one object that needs the lower ring too
    (polar 70): from above, the unexplored space under its wings and fuselage blocks every finger box."""
    found = {}
    low_ring = [Viewpoint(a, 70.0) for a in range(0, 360, 45)]
    for oid in PAPER12:
        with Scene(oid, yaw_deg=0.0, ycb_root=ycb_root) as scene:
            s = capture(scene, ALL_AROUND + (low_ring if oid == "072-a_toy_airplane" else [])).state
            g = synthesize(s)
            found[oid] = g
            if g is None:
                continue
            assert g.width <= 0.08 + 1e-12 and g.quality >= 150
            assert_collision_free(g, fused_collision_points(s))
            if not g.is_thin:
                # pair grasps clear the true surface up to the voxel quantisation (voxel centroids sit up to
                # half a voxel diagonal inside convex rims); thin (single-point) grasps can overlap a wall
                # thicker than one voxel by design (3.4)
                pts, _ = trimesh.sample.sample_surface(scene.mesh, 20000, seed=0)
                pw = transform_points(scene.object_pose, pts)
                for name, T, lo, hi in gripper_boxes(g):
                    local = transform_points(np.linalg.inv(T), pw)
                    inside = np.all((local >= lo) & (local <= hi), axis=1)
                    depth = np.minimum(local[inside] - lo, hi - local[inside]).min(axis=1, initial=0.0)
                    assert depth.max(initial=0.0) <= V * math.sqrt(3) / 2, (oid, name)
    missing = [k for k, g in found.items() if g is None]
    assert not missing, f"no grasp for {missing}"


def test_neighbour_offset_is_zero_inside_a_plane_and_large_at_its_edge():
    """A 7.5 mm grid on z = 0: a point in the middle has its 10 nearest neighbours around it (offset 1.5 mm: the 10th is one of four ties); a
    corner point has them all on one side (11 mm); max_neighbour_offset removes the edge, not the middle."""
    from avlib.grasp.synthesis import neighbour_offset

    g = np.arange(9) * 0.0075
    P = np.array([(x, y, 0.0) for x in g for y in g])
    N = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    mid, corner = 4 * 9 + 4, 0
    off = neighbour_offset(P, N, np.array([mid, corner]), 10)
    assert off[0] <= 0.0016 and off[1] > 0.01


def test_no_grasp_proved_before_the_patch_test_is_the_full_searchs_answer():
    """`_axis_blocks_all` (no antipodal pair among the pre-patch contacts and every thin candidate's axis cube
    holds a point) skips the contact-patch test only where the full search finds no grasp either; synthesis
    returns the same grasp with and without it, on rendered prism states of growing view sets."""
    from dataclasses import replace

    from avlib.grasp.synthesis import _axis_blocks_all, _height_curvature_ok

    cfg = GraspConfig()
    with pytest.raises(ValueError, match="normal_orientation"):  # refused up front, not only where it is used
        replace(cfg, normal_orientation="inward")
    rng = np.random.default_rng(5)
    states = []
    for obj, yaw in (("prism_10x8x4", 20.0), ("prism_20x6x5", 75.0)):
        with Scene(obj, yaw_deg=yaw) as scene:
            for _ in range(4):
                vps = [START]
                for d in rng.integers(0, 8, size=3):
                    vps.append(move(vps[-1], int(d)))
                cap = capture(scene, vps)
                states += cap.states
    proved = found = 0
    for s in states:
        P, U = s.object_points, s.unexplored_points
        n, curv, _ = contact_normals(s, cfg)
        full = synthesize(s, info={})  # with info the search never takes the shortcut
        fast = synthesize(s)
        ok = _height_curvature_ok(P, n, curv, cfg)
        blocked = _axis_blocks_all(P, U, n, ok, cfg)
        # neither depends on the normals' signs (synthesis asks them before orienting the normals)
        flipped = n * np.where(rng.random(len(n)) < 0.5, -1.0, 1.0)[:, None]
        offset_cfg = replace(cfg, max_neighbour_offset=0.002)  # the filter that reads the normals
        assert np.array_equal(_height_curvature_ok(P, flipped, curv, offset_cfg),
                              _height_curvature_ok(P, n, curv, offset_cfg))
        assert _axis_blocks_all(P, U, flipped, ok, cfg) == blocked
        if blocked:
            proved += 1
            assert full is None
        assert (fast is None) == (full is None)
        if full is not None:
            found += 1
            assert np.array_equal(fast.contacts, full.contacts) and fast.quality == full.quality
            assert fast.approach_pitch_deg == full.approach_pitch_deg
    # the proof applies to many of these states but not to the ones with a grasp
    assert proved >= len(states) // 4 and found >= 1, (proved, found, len(states))
    # other settings the proof must respect: no thin candidates, no curvature filter, the neighbour-offset filter,
    # normals oriented by the centroid only
    for other in (replace(cfg, thin_candidates=False), replace(cfg, curvature_filter=False),
                  replace(cfg, max_neighbour_offset=0.004), replace(cfg, normal_orientation="centroid")):
        for s in states:
            full, fast = synthesize(s, other, info={}), synthesize(s, other)
            assert (fast is None) == (full is None), other
            if full is not None:
                assert np.array_equal(fast.contacts, full.contacts) and fast.quality == full.quality


def test_witness_pretest_flags_only_true_collisions():
    """GripperChecker._witness_bad (float32, inside by a 1e-4 margin) says a pitch collides only when, counted
    exactly in float64, some box of that pitch holds more witnesses than it allows; and it finds most of them."""
    cfg = GraspConfig()
    rng = np.random.default_rng(9)
    checker = GripperChecker(np.zeros((1, 3)), cfg.standoff, cfg.finger_z_offset, cfg.finger_allowance,
                             cfg.approach_pitches_deg)
    flagged = truth = 0
    for _ in range(40):
        K = 16
        c = np.array(CENTRE + (TABLE_Z + 0.04,)) + rng.uniform(-0.05, 0.05, (K, 3))
        axis = rng.normal(size=(K, 3))
        p1, p2 = c + 0.02 * axis, c - 0.02 * axis
        R, ok = base_frames(p1, p2)
        R, c, w = R[ok], c[ok], rng.uniform(0.01, 0.08, ok.sum())
        checker._wit = c[0] + rng.uniform(-0.15, 0.15, (80, 3))  # witnesses all around
        bad = checker._witness_bad(R, c, w)
        for k in range(len(c)):
            boxes = gripper_model_boxes(float(w[k]), cfg.finger_z_offset, cfg.finger_allowance)
            for a_i, a in enumerate(cfg.approach_pitches_deg):
                T = hand_pose(R[k], c[k], a, cfg.standoff)
                local = (checker._wit - T[:3, 3]) @ T[:3, :3]
                exact = any(b.contains(local).sum() > b.allowed for b in boxes)
                truth += exact
                flagged += bool(bad[k, a_i])
                assert exact or not bad[k, a_i], (k, a)
    assert flagged > 0.9 * truth > 0, (flagged, truth)
    # a witness 10 nm outside the camera box (which allows none) never counts; 10 um inside it does
    R, _ = base_frames(np.array([[0.45, 0.03, 0.2]]), np.array([[0.45, -0.03, 0.2]]))
    c, w = np.array([[0.45, 0.0, 0.2]]), np.array([0.06])
    cam = gripper_model_boxes(0.06, cfg.finger_z_offset, cfg.finger_allowance)[0]
    T = hand_pose(R[0], c[0], cfg.approach_pitches_deg[0], cfg.standoff)
    mid = (np.array(cam.lo) + np.array(cam.hi)) / 2
    for gap, flags in ((1e-8, False), (-1e-5, True)):
        corner = np.array([cam.hi[0] + gap, mid[1], mid[2]])  # beyond / inside the +x face
        checker._wit = (T[:3, :3] @ corner + T[:3, 3])[None]
        assert bool(checker._witness_bad(R, c, w)[0, 0]) == flags, gap
