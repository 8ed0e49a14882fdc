"""From depth frames to the fused environment state (paper §3.2): depth -> world cloud, table and object
segmentation, PCL-style voxel fusion, the unexplored lattice and its occlusion update, multi-view capture, and the
cloud helpers (k-d trees, normals, tangent frames) that grasp synthesis and the heuristics share. World frame,
metres. May import avlib.sim and the base modules. The capture function is avlib.perception.capture.capture
(the name `capture` in this package is its module).
"""
from __future__ import annotations

from avlib.exports import lazy_exports

# public name -> the submodule that defines it (imported on first use: avlib/exports.py)
_EXPORTS = {
    "PerceptionError": "cloud", "EmptyDepthError": "cloud", "NoObjectError": "cloud", "TablePlane": "cloud",
    "View": "cloud", "observe": "cloud", "depth_to_world": "cloud", "voxel_downsample": "cloud",
    "EnvironmentState": "state", "Lattice": "state", "make_lattice": "state",
    "Capture": "capture", "save_npz": "capture", "save_rrd": "capture",
    "kdtree": "normals", "normals_and_curvature": "normals", "tangent_frames": "normals",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
