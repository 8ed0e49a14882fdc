"""The simulated world (paper §3.1): the object catalogue (YCB meshes under the YCB root, procedural objects), the
pybullet scene with its table and settled object, the open3d and pybullet depth renderers, depth-noise models,
the physics grasp trial with the Panda hand, and Panda reachability. World frame: z up, robot base at the origin,
metres. May import only the base modules (avlib.config, geometry, files, paths, viz); nothing here knows about
perception, grasps or policies.
"""
from __future__ import annotations

from avlib.sim.client import PybulletOwner
from avlib.sim.noise import apply_noise
from avlib.sim.objects import (
    PAPER12,
    TRAIN_OBJECTS,
    ObjectError,
    ObjectSpec,
    StablePose,
    available_objects,
    get_object,
    resolve_objects,
    ycb_ids,
    ycb_root,
)
from avlib.sim.reach import PandaReach
from avlib.sim.scene import Open3DRenderer, PybulletRenderer, Scene, SettleError
from avlib.sim.trial import TrialResult, try_grasp
from avlib.sim.ycb_fetch import fetch_ycb

__all__ = ["PybulletOwner", "ObjectError", "ObjectSpec", "StablePose", "PAPER12", "TRAIN_OBJECTS", "available_objects", "get_object", "resolve_objects", "ycb_ids", "ycb_root", "Scene", "SettleError", "Open3DRenderer", "PybulletRenderer", "apply_noise", "TrialResult", "try_grasp", "PandaReach", "fetch_ycb"]
