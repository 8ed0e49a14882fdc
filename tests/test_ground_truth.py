"""Grasps and unexplored space against the simulation's ground truth (the true mesh), over every shared object.

Issue 12 item 2: no chosen grasp may hold true-surface samples inside a finger, palm, camera or axis-check box
(beyond half a voxel's diagonal, 6.5 mm, docs/method.md M3.11); and lattice points well inside a solid object must
never leave the unexplored set, whatever the views (the first view's region bound included, M2.6).
"""
import numpy as np
import pytest

from avlib.geometry import Viewpoint, move
from avlib.grasp import truth
from avlib.grasp.synthesis import GraspConfig, synthesize
from avlib.perception.capture import capture
from avlib.sim.objects import ycb_ids
from avlib.sim.scene import SettleError, first_settled_scene

START = Viewpoint(180.0, 180.0 / 7.0)
VIEW_SETS = {
    "start": [START],
    "start+NE": [START, move(START, "NE")],
    "ring45": [START] + [Viewpoint(a, 45.0) for a in range(0, 360, 45)],
    "all-around": ([START] + [Viewpoint(a, 45.0) for a in range(0, 360, 45)]
                   + [Viewpoint(a, 70.0) for a in range(0, 360, 45)] + [Viewpoint(0.0, 0.0)]),
}
YAWS = (0.0, 90.0)  # each object is checked at one of them, alternating along the sorted ids (CI time) ...
KNOWN_BAD = {"003_cracker_box": 90.0, "021_bleach_cleanser": 0.0}  # ... except where a bad grasp was once found
DEPTH = 0.006  # m: deeper than the 1 % depth tolerance of the occlusion update at the viewsphere's 0.4 m


def _yaw(i: int, obj: str) -> float:
    """The yaw (deg) object `obj`, the i-th of the sorted ids, is checked at."""
    return KNOWN_BAD.get(obj, YAWS[i % len(YAWS)])


def _objects() -> list[str]:
    return ycb_ids()


@pytest.fixture(scope="module")
def ground_truth(ycb_root):
    """Per (object, yaw): grasp-box violations per view set, interior points lost per view set, or the settle
    error of an object whose listed pose does not stand."""
    import os

    old = os.environ.get("AVLIB_YCB_ROOT")
    os.environ["AVLIB_YCB_ROOT"] = str(ycb_root)
    out = {}
    try:
        for i, obj in enumerate(_objects()):
            yaw = _yaw(i, obj)
            try:
                scene = first_settled_scene(obj, yaw)  # the first listed pose that stands
            except SettleError as exc:
                out[obj, yaw] = str(exc)
                continue
            with scene:
                samples = truth.surface_samples(scene.mesh.vertices, scene.mesh.faces, scene.object_pose)
                rec = {"grasps": {}, "lost": {}, "n_inside": 0}
                for name, views in VIEW_SETS.items():
                    cap = capture(scene, views)
                    st = cap.state
                    if name == "start":
                        pts = st.lattice.all_points()
                        inside = pts[truth.signed_distance(scene.mesh.vertices, scene.mesh.faces, scene.object_pose,
                                                            pts) < -DEPTH]
                        rec["n_inside"] = len(inside)
                    unexp = {tuple(p) for p in np.round(st.unexplored_points, 6)}
                    rec["lost"][name] = sum(tuple(p) not in unexp for p in np.round(inside, 6))
                    g = synthesize(st, GraspConfig())
                    if g is not None:
                        rec["grasps"][name] = {k: c for k, c in truth.box_intrusions(g, samples).items() if c}
                out[obj, yaw] = rec
    finally:
        if old is None:
            os.environ.pop("AVLIB_YCB_ROOT", None)
        else:
            os.environ["AVLIB_YCB_ROOT"] = old
    return out


@pytest.mark.slow
def test_no_chosen_grasp_cuts_the_true_surface(ground_truth):
    """Every shared object at one of two yaws (alternating; 003 and 021 at their once-bad yaws) from four view sets
    (start; start + NE; a ring at polar 45; all around): no gripper box of the chosen grasp holds a true-surface
    sample deeper than 6.5 mm (before the swept first-view column, `benchmarks/grasp.py --truth` at 4 yaws found 3
    such grasps: 003 at yaw 90 and 270, 021 at yaw 0)."""
    bad = {(o, y, v): b for (o, y), rec in ground_truth.items() if isinstance(rec, dict)
           for v, b in rec["grasps"].items() if b}
    n = sum(len(rec["grasps"]) for rec in ground_truth.values() if isinstance(rec, dict))
    assert n >= 30, f"only {n} grasps found: the check covers too little"
    assert not bad, f"grasps cutting the true object: {bad}"


@pytest.mark.slow
def test_interior_of_every_object_stays_unexplored(ground_truth):
    """Lattice points deeper than 6 mm inside the true mesh stay unexplored from every view set (the 1 % depth
    tolerance of the occlusion update frees at most ~4 mm behind a seen surface)."""
    lost = {(o, y, v): n for (o, y), rec in ground_truth.items() if isinstance(rec, dict)
            for v, n in rec["lost"].items() if n}
    assert sum(rec["n_inside"] for rec in ground_truth.values() if isinstance(rec, dict)) > 1000
    assert not lost, f"interior lattice points declared free: {lost}"


@pytest.mark.slow
def test_every_shared_object_is_covered(ground_truth):
    """Every object of the YCB root took part, at its yaw, in a pose that stands (022_windex_bottle falls over
    as scanned, upright, and is checked lying down: avlib.sim.objects.novel_poses)."""
    failed = sorted({o for (o, _), rec in ground_truth.items() if isinstance(rec, str)})
    assert len({o for o, _ in ground_truth}) == len(_objects())
    assert not failed, f"objects with no pose that settles: {failed}"
