"""What a view frees: the heuristics' prediction against the occlusion update of the rendered view, and the
bounded unexplored lattice (docs/method.md M2.6, M4.5). YCB states; the meshes are the simulation's ground truth."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from avlib.config import paper
from avlib.episode.engine import ViewCache
from avlib.geometry import Viewpoint, camera_pose, is_valid, move
from avlib.perception.state import image_pixels, keep_mask, lattice_grid, make_lattice, seeable_mask
from avlib.policies.heuristics import UsefulVisibility

CFG = paper()
START = Viewpoint(*CFG.viewsphere.start)


def _tally(objects, credit: bool, mode: str = "grasp") -> tuple[np.ndarray, int]:
    """(tp, fp, fn, tn) of predicted vs rendered freed samples over the 8 moves from the start state, and the
    number of predicted points outside the candidate image."""
    from avlib.sim.scene import Scene

    t = np.zeros(4)
    outside = 0
    for obj, yaw in objects:
        with Scene(obj, yaw_deg=yaw) as sc:
            cache = ViewCache(sc, CFG)
            st = cache.start_state(START)
            uv = UsefulVisibility(st, CFG, mode, 1000, credit_outside_image=credit)
            for d in range(8):
                vp = move(START, d)
                if not is_valid(vp):
                    continue
                pred = uv.visible(vp)
                view = cache._with_depth(cache.view(vp))
                inside = image_pixels(uv.samples, view.camera_pose, CFG.camera)[3]
                outside += int((pred & ~inside).sum())
                freed = ~keep_mask(uv.samples, view, st.lattice.table_z, CFG.camera,
                                   CFG.perception.occlusion_factor, keep_outside=True)
                assert not (freed & ~inside).any(), "the update freed a point outside the view's image"
                t += [(pred & freed).sum(), (pred & ~freed).sum(), (~pred & freed).sum(), (~pred & ~freed).sum()]
    return t, outside


@pytest.mark.slow
def test_predicted_freed_points_are_freed_by_the_rendered_view(ycb_root, monkeypatch):
    """Render each candidate view, apply the update, compare: >= 90 % of the points the 3-D heuristic credits
    are really freed (measured 0.95 on four objects; benchmarks/heuristics.py), none lies outside the image;
    the original's rule (crediting points outside the image) credits many the update keeps (0.60)."""
    monkeypatch.setenv("AVLIB_YCB_ROOT", str(ycb_root))
    objs = [("003_cracker_box", 30.0), ("035_power_drill", 88.0)]
    (tp, fp, fn, tn), outside = _tally(objs, credit=False)
    assert outside == 0
    assert tp / (tp + fp) >= 0.90
    assert (tp + tn) / (tp + fp + fn + tn) >= 0.80
    (tp2, fp2, _, _), outside2 = _tally(objs, credit=True)
    assert outside2 > 0
    assert tp2 / (tp2 + fp2) < tp / (tp + fp) - 0.2
    assert tp2 == tp  # the same points inside the image are credited either way


@pytest.mark.slow
def test_3d_heuristic_frees_what_it_predicts_on_the_power_drill(ycb_root, monkeypatch):
    """The power drill at yaw 88: crediting only points inside the candidate images, the 3-D heuristic needs
    BFS's 2 moves (with the original's rule it zig-zags between low views and fails)."""
    from avlib.sim.scene import Scene
    from avlib.study.dispatch import run_named_episode

    monkeypatch.setenv("AVLIB_YCB_ROOT", str(ycb_root))
    steps = {}
    for name in ("bfs", "heuristic3d"):
        with Scene("035_power_drill", yaw_deg=88.0) as sc:
            rec = run_named_episode(sc, name, seed=0, config=CFG)
        assert rec.success, name
        steps[name] = rec.steps
    assert steps == {"bfs": 2, "heuristic3d": 2}


def test_lattice_reaches_every_collision_box_of_the_gripper():
    """Unexplored points farther from every grasp centre than the gripper's reach cannot enter a collision
    box: the bounded lattice's margin covers that reach (and is cut only where the original's extent is wider)."""
    from avlib.grasp.collision import basic_finger_boxes, gripper_model_boxes, reach_radius
    from avlib.grasp.synthesis import GraspConfig

    g = GraspConfig()
    reach = reach_radius(list(basic_finger_boxes(g.max_width, g.standoff))
                         + list(gripper_model_boxes(g.max_width, g.finger_z_offset, 0)), g.standoff)
    pc = CFG.perception
    assert reach <= pc.lattice_margin
    lo_o, hi_o = np.array([0.40, -0.05, 0.125]), np.array([0.50, 0.05, 0.25])
    tc = np.asarray(CFG.table.centre)
    origin, shape = lattice_grid(lo_o, hi_o, tc, pc)
    top = origin + pc.unexplored_spacing * (np.array(shape) - 1)
    assert np.all(origin[:2] <= lo_o[:2] - reach) and np.all(top >= hi_o + reach)
    wide = dataclasses.replace(pc, lattice_margin=None)
    origin0, shape0 = lattice_grid(lo_o, hi_o, tc, wide)
    offset = (origin - origin0) / pc.unexplored_spacing  # a sub-grid of the original: same node positions
    assert np.allclose(offset, np.round(offset)) and np.all(offset >= -1e-9)
    assert np.prod(shape) < 0.6 * np.prod(shape0)


def test_seeable_mask_on_points_with_known_answers():
    """Hand-worked points, and agreement with a brute-force scan over a denser camera grid."""
    vs, cam = CFG.viewsphere, CFG.camera
    c = np.asarray(vs.centre)
    # centre; on a camera's axis; below the table on the top camera's axis (occlusion ignored); above the top
    # camera (behind it, and 68 deg above every low camera's axis); far out on the axis of the camera opposite
    pts = np.array([c, c + [0.05, 0.05, 0.1], c + [0, 0, -0.35], c + [0.0, 0.0, 1.0], c + [1.5, 0.0, 0.0]])
    assert seeable_mask(pts, vs, cam).tolist() == [True, True, True, False, True]
    rng = np.random.default_rng(0)
    P = c + rng.uniform([-0.6, -0.6, -0.3], [0.6, 0.6, 0.9], size=(600, 3))
    brute = np.zeros(len(P), bool)
    for a in np.arange(1.5, 360, 3.0):  # a different, denser grid than the function's
        for p in np.arange(0.0, vs.max_polar_deg + 1e-9, 1.7):
            brute |= image_pixels(P, camera_pose(Viewpoint(float(a), float(p)), vs), cam)[3]
    got = seeable_mask(P, vs, cam)
    assert 0.2 * len(P) < brute.sum() < 0.9 * len(P)
    assert (brute != got).sum() <= 0.01 * len(P)  # the few differences lie between grid cameras


@pytest.mark.slow
def test_no_lattice_point_is_unseeable_at_paper_defaults(ycb_root, monkeypatch):
    """The first view bounds the region, so at paper defaults every lattice point above the table is inside some
    viewsphere camera's image (drop_unseeable would drop nothing)."""
    from avlib.sim.scene import Scene

    monkeypatch.setenv("AVLIB_YCB_ROOT", str(ycb_root))
    for obj in ("003_cracker_box", "072-a_toy_airplane"):
        with Scene(obj, yaw_deg=30.0) as sc:
            cache = ViewCache(sc, CFG)
            lat = make_lattice(cache._with_depth(cache.view(START)), CFG)
        above = lat.candidates[lat.candidates[:, 2] >= lat.table_z]
        assert len(above) > 1000
        assert seeable_mask(above, CFG.viewsphere, CFG.camera).all()


@pytest.mark.slow
def test_bounded_lattice_finds_the_same_grasps(ycb_root, monkeypatch):
    """Dropping lattice points beyond the gripper's reach changes no grasp: the same grasp (or none) on
    states of several view sets, with the bounded and the original lattice."""
    from avlib.episode.engine import default_synthesizer
    from avlib.sim.scene import Scene

    monkeypatch.setenv("AVLIB_YCB_ROOT", str(ycb_root))
    wide = CFG.with_(perception=dataclasses.replace(CFG.perception, lattice_margin=None))
    synth = default_synthesizer()
    found = 0
    for obj, yaw in (("003_cracker_box", 90.0), ("025_mug", 30.0), ("035_power_drill", 88.0)):
        with Scene(obj, yaw_deg=yaw) as sc:
            grasps = []
            for cfg in (CFG, wide):
                cache = ViewCache(sc, cfg)
                st = cache.start_state(START)
                out = []
                for path in ([], [0], [4], [6, 6]):
                    s, vp = st, START
                    for d in path:
                        vp = move(vp, d)
                        s = cache.add(s, vp)
                    g = synth(s)
                    out.append(None if g is None else np.round(np.asarray(g.hand_pose), 6))
                grasps.append(out)
        for a, b in zip(*grasps):
            assert (a is None) == (b is None)
            if a is not None:
                found += 1
                assert np.allclose(a, b)
    assert found >= 3
