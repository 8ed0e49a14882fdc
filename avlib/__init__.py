"""avlib: active vision for robotic grasping (Natarajan, Brown & Calli 2021), ROS-free and CPU-only.

Data flows one way: objects -> sim -> perception -> grasp -> policy -> episode -> benchmark -> metrics.
"""
from __future__ import annotations

__version__ = "0.1.0"

try:  # gymnasium registration of the active-vision environment (avlib.learning.gym_env; idempotent, no torch import)
    import gymnasium as _gym

    if "avlib/ActiveVision-v0" not in _gym.registry:
        _gym.register(id="avlib/ActiveVision-v0", entry_point="avlib.learning.gym_env:ActiveVisionEnv")
    del _gym
except ImportError:  # gymnasium is optional: only reinforcement-learning users need the environment
    pass
