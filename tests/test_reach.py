"""Panda reachability (avlib.sim.reach)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from avlib.sim.reach import HAND_LINK, READY, PandaReach

TABLE = np.array([0.45, 0.0, 0.125])
GRASP_CENTRE_Z = 0.1031


@dataclass
class Grasp:
    hand_pose: np.ndarray


def topdown(centre) -> np.ndarray:
    """Hand pose with the approach straight down (hand z = -world z), closing along world y."""
    T = np.eye(4)
    T[:3, :3] = np.diag([-1.0, 1.0, -1.0])
    T[:3, 3] = np.asarray(centre, float) + [0, 0, GRASP_CENTRE_Z]
    return T


@pytest.fixture(scope="module")
def reach():
    with PandaReach() as r:
        yield r


def test_topdown_above_table_centre_reachable(reach):
    T = topdown(TABLE + [0, 0, 0.10])
    assert reach.reachable(T)
    ok, reason = reach.check_grasp(Grasp(T))
    assert ok and reason == "ok"
    # the solution really puts the panda_hand link frame at the pose (identity frame mapping, or the 180 deg flip)
    Tq = reach.fk(reach.last_q)
    assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 0.01
    assert np.allclose(Tq[:3, 2], T[:3, 2], atol=0.09)  # same approach axis
    assert abs(abs(Tq[:3, 1] @ T[:3, 1]) - 1) < 0.01  # same closing axis (up to the symmetric flip)


def test_far_pose_unreachable(reach):
    ok, reason = reach.check_grasp(Grasp(topdown([1.5, 0.0, 0.3])))
    assert not ok and "unreachable" in reason


def test_behind_robot_below_table_unreachable(reach):
    T = topdown([-0.4, 0.0, -0.05 - GRASP_CENTRE_Z])  # hand origin 5 cm below the robot's mounting plane
    assert not reach.reachable(T)
    assert not reach.check_pose(T)[0]


def test_deterministic(reach):
    T = topdown(TABLE + [0.1, 0.15, 0.05])
    a = reach.check_pose(T)
    b = reach.check_pose(T)
    assert a == b


def test_fk_is_the_panda_hand_link_frame(reach):
    import pybullet as pb

    T = reach.fk(READY)
    st = pb.getLinkState(reach.robot, HAND_LINK, computeForwardKinematics=True, physicsClientId=reach.client)
    assert np.allclose(T[:3, 3], st[4])
    # fingers slide along the hand y axis from z = 0.0584 (our hand frame)
    left = pb.getLinkState(reach.robot, 9, computeForwardKinematics=True, physicsClientId=reach.client)
    p = T[:3, :3].T @ (np.asarray(left[4]) - T[:3, 3])
    assert np.allclose(p, [0.0, 0.04, 0.0584], atol=1e-6)
    # ready pose: the hand points down
    assert T[2, 2] < -0.99
