"""From depth frames to the fused environment state (paper §3.2): depth -> world cloud, table and object
segmentation, PCL-style voxel fusion, the unexplored lattice and its occlusion update, multi-view capture, and the
cloud helpers (k-d trees, normals, tangent frames) that grasp synthesis and the heuristics share. World frame,
metres. May import avlib.sim and the base modules.
"""
from __future__ import annotations

from avlib.perception.capture import Capture, capture, save_npz, save_rrd
from avlib.perception.cloud import (
    EmptyDepthError,
    NoObjectError,
    PerceptionError,
    TablePlane,
    View,
    depth_to_world,
    observe,
    voxel_downsample,
)
from avlib.perception.normals import kdtree, normals_and_curvature, tangent_frames
from avlib.perception.state import EnvironmentState, Lattice, make_lattice

__all__ = ["PerceptionError", "EmptyDepthError", "NoObjectError", "TablePlane", "View", "observe", "depth_to_world", "voxel_downsample", "EnvironmentState", "Lattice", "make_lattice", "Capture", "capture", "save_npz", "save_rrd", "kdtree", "normals_and_curvature", "tangent_frames"]
