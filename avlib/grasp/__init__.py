"""Antipodal parallel-jaw grasp synthesis on a fused state (paper §3.3, Algorithm 2): contact filtering with the
contact-patch test, candidate pairs and their ordering, gripper frames and the box collision model against the
object and the unexplored region. `synthesize(state) -> Grasp | None`. World frame, metres. May import
avlib.perception, avlib.sim and the base modules.
"""
from __future__ import annotations

from avlib.grasp.collision import Box, GripperChecker
from avlib.grasp.patch import PatchParams, patch_ok
from avlib.grasp.synthesis import (
    ORIGINAL_PITCHES_DEG,
    Grasp,
    GraspConfig,
    contact_normals,
    gripper_boxes,
    points_in_gripper,
    synthesize,
)

__all__ = ["Grasp", "GraspConfig", "ORIGINAL_PITCHES_DEG", "synthesize", "gripper_boxes", "points_in_gripper", "contact_normals", "PatchParams", "patch_ok", "Box", "GripperChecker"]
