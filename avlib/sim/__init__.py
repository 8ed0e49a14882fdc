"""The simulated world (paper §3.1): the object catalogue (YCB meshes under the YCB root, procedural objects), the
pybullet scene with its table and settled object, the open3d and pybullet depth renderers, depth-noise models,
the physics grasp trial with the Panda hand, and Panda reachability. World frame: z up, robot base at the origin,
metres. May import only the base modules (avlib.config, geometry, files, paths, viz); nothing here knows about
perception, grasps or policies.
"""
from __future__ import annotations

from avlib.exports import lazy_exports

# public name -> the submodule that defines it (imported on first use: avlib/exports.py)
_EXPORTS = {
    "PybulletOwner": "client",
    "ObjectError": "objects", "ObjectSpec": "objects", "StablePose": "objects", "PAPER12": "objects",
    "TRAIN_OBJECTS": "objects", "available_objects": "objects", "get_object": "objects", "resolve_objects": "objects",
    "ycb_ids": "objects", "ycb_root": "objects",
    "Scene": "scene", "SettleError": "scene", "Open3DRenderer": "scene", "PybulletRenderer": "scene",
    "apply_noise": "noise",
    "TrialResult": "trial", "try_grasp": "trial",
    "PandaReach": "reach",
    "fetch_ycb": "ycb_fetch",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
