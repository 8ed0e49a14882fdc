"""Antipodal parallel-jaw grasp synthesis on a fused state (paper §3.3, Algorithm 2): contact filtering with the
contact-patch test, candidate pairs and their ordering, gripper frames and the box collision model against the
object and the unexplored region. `synthesize(state) -> Grasp | None`. World frame, metres. May import
avlib.perception, avlib.sim and the base modules.
"""
from __future__ import annotations

from avlib.exports import lazy_exports

# public name -> the submodule that defines it (imported on first use: avlib/exports.py)
_EXPORTS = {
    "Grasp": "synthesis", "GraspConfig": "synthesis", "ORIGINAL_PITCHES_DEG": "synthesis", "synthesize": "synthesis",
    "gripper_boxes": "synthesis", "points_in_gripper": "synthesis", "contact_normals": "synthesis",
    "PatchParams": "patch", "patch_ok": "patch",
    "Box": "collision", "GripperChecker": "collision",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
