"""Capture a list of viewpoints of one object: render, perceive, fuse (sim -> perception), and save.

The .npz written by `save_npz` is the command-line contract of `python -m avlib capture` (docs/method.md M9.2).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from avlib.config import AvConfig
from avlib.files import atomic_write
from avlib.geometry import Viewpoint
from avlib.perception.cloud import View, observe
from avlib.perception.state import EnvironmentState
from avlib.sim.scene import Scene


@dataclass
class Capture:
    """The fused state after each view, with per-view timings (s)."""

    object_id: str
    yaw_deg: float
    scene_object_pose: np.ndarray  # (4,4) world-from-mesh
    mesh_path: str
    K: np.ndarray
    views: list[View] = field(default_factory=list)
    states: list[EnvironmentState] = field(default_factory=list)  # state after views[:k+1]
    render_s: list[float] = field(default_factory=list)
    view_times_s: list[float] = field(default_factory=list)  # render + cloud + segmentation + fusion + update

    @property
    def state(self) -> EnvironmentState:
        return self.states[-1]


def capture(scene: Scene, viewpoints: Sequence[Viewpoint], renderer: str | None = None,
            config: AvConfig | None = None) -> Capture:
    """Render and fuse the viewpoints in order; the first one defines the unexplored lattice."""
    cfg = config or scene.config
    out = Capture(scene.spec.id, scene.yaw_deg, scene.object_pose.copy(), str(scene.spec.mesh_path),
                  cfg.camera.K)
    state: EnvironmentState | None = None
    for vp in viewpoints:
        t0 = time.perf_counter()
        depth, T = scene.render(vp, renderer)
        t1 = time.perf_counter()
        view = observe(depth, T, vp, cfg)
        state = EnvironmentState.start(view, cfg) if state is None else state.add(view)
        _ = state.object_points, state.unexplored_points  # fusion + update happen here (cached)
        out.view_times_s.append(time.perf_counter() - t0)
        out.render_s.append(t1 - t0)
        out.views.append(view)
        out.states.append(state)
    return out


def save_npz(cap: Capture, path: str | Path) -> Path:
    """Write the capture file of docs/method.md M9.2 (world m; camera axes x right, y down, z forward)."""
    st = cap.state
    arrays = dict(
        object_points=st.object_points.astype(np.float64),
        unexplored_points=st.unexplored_points.astype(np.float64),
        table_height=np.float64(st.table_height),
        object_pose=cap.scene_object_pose,
        mesh_path=np.str_(cap.mesh_path),
        camera_poses=np.stack([v.camera_pose for v in cap.views]),
        K=cap.K,
        view_times_s=np.asarray(cap.view_times_s, np.float64),
        viewpoints_deg=np.asarray([[v.viewpoint.azimuth, v.viewpoint.polar] for v in cap.views]),
    )
    return atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))


def save_rrd(cap: Capture, path: str | Path) -> Path:
    """Rerun recording: one time step per view (camera pinhole, depth, fused object cloud, unexplored)."""
    from avlib.viz import RrdView, write_views_rrd

    cfg = cap.state.config.camera
    views = [RrdView(label=f"view {k} {v.viewpoint}", camera_pose=v.camera_pose, K=cap.K, width=cfg.width,
                     height=cfg.height, depth=v.depth, object_points=s.object_points,
                     unexplored_points=s.unexplored_points)
             for k, (v, s) in enumerate(zip(cap.views, cap.states))]
    return write_views_rrd(path, views)
