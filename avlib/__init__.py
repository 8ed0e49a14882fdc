"""avlib: active vision for robotic grasping (Natarajan, Brown & Calli 2021), ROS-free and CPU-only.

Data flows one way: objects -> sim -> perception -> grasp -> policy -> episode -> benchmark -> metrics.
"""
from __future__ import annotations

__version__ = "0.1.0"
