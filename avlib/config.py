"""Configuration dataclasses and the "paper" preset.

Units: metres, degrees for user-facing angles, seconds. Frames: world z up, robot base at the origin.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

MAX_MOVES = 5  # moves an episode may make after the start view (docs/method.md M4.0)
FAILED_STEPS = MAX_MOVES + 1  # steps a failed episode counts as in averages, the paper's "failed = 6" (M6.3)


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole depth camera (original Gazebo sim camera). Pixel (u, v) centres at integer coordinates."""

    width: int = 640
    height: int = 480
    fx: float = 554.254691191187
    fy: float = 554.254691191187
    cx: float = 320.5
    cy: float = 240.5
    near: float = 0.10  # m, depth below this is NaN
    far: float = 3.0  # m, depth above this is NaN

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class ViewsphereConfig:
    """Viewsphere centred on the table-top centre; angles in degrees."""

    centre: tuple[float, float, float] = (0.45, 0.0, 0.125)
    radius: float = 0.40
    step_deg: float = 20.0
    max_polar_deg: float = 85.0
    start: tuple[float, float] = (180.0, 180.0 / 7.0)  # (azimuth, polar)


@dataclass(frozen=True)
class TableConfig:
    """The static box the objects stand on (top face at centre z)."""

    centre: tuple[float, float, float] = (0.45, 0.0, 0.125)  # top-face centre, m
    size: tuple[float, float, float] = (0.40, 0.60, 0.20)  # x, y, z extent, m


NoiseModel = Literal["none", "gaussian", "dexnet", "grazing"]


@dataclass(frozen=True)
class NoiseConfig:
    """Depth-noise models (all off by default, as in the paper's simulation).

    gaussian: z += n, n ~ N(0, sigma = z * gaussian_percent / 100) clipped to +-sigma (original code).
    dexnet: multiplicative gamma(k = gamma_shape, theta = 1/k) times depth, plus a Gaussian field
        correlated over `gp_rescale` pixels with std `gp_sigma` m (Dex-Net / Mahler et al. 2017).
    grazing: pixels whose surface normal makes an angle > grazing_deg with the viewing ray are dropped
        with probability rising linearly to 1 at 90 deg (start of the ramp: grazing_deg).
    """

    models: tuple[str, ...] = ()
    gaussian_percent: float = 1.0
    gamma_shape: float = 1000.0
    gp_sigma: float = 0.0005
    gp_rescale: int = 8
    grazing_deg: float = 70.0
    seed: int = 0


@dataclass(frozen=True)
class PerceptionConfig:
    """Cloud fusion, segmentation and unexplored-region settings (docs/method.md M2.4-M2.7)."""

    voxel: float = 0.0075  # m, PCL-style voxel leaf
    unexplored_spacing: float = 0.0075  # m
    unexplored_scale: float = 3.0
    unexplored_min_margin_xy: float = 0.30  # m
    unexplored_min_margin_z: float = 0.25  # m
    unexplored_below_table: float = 0.01  # lattice starts this far below the table-top centre, m
    # the lattice spans the first view's object bbox grown by this (m) in x, y and up, never more than the
    # original's extent above; None = the original's extent (scale, min margins). 0.20 = the gripper's reach
    # from a grasp centre (0.169 m, farthest hand-box corner) + 3 cm for object parts the first view misses:
    # farther points cannot enter any collision box (docs/method.md M2.6)
    lattice_margin: float | None = 0.20
    # drop lattice points that no camera on the viewsphere (polar <= max) can ever have inside its image
    drop_unseeable: bool = False  # at paper defaults the first view already leaves none (tested)
    occlusion_factor: float = 0.99  # a point is occluded iff measured depth <= factor * its depth
    # the original also deletes the points that project outside LATER views' images (they were never seen);
    # we keep them (False); True reproduces the original. The first view always bounds the region.
    delete_outside_image: bool = False
    # the first view bounds the region (original): lattice points outside its image count as explored ...
    first_view_bounds: bool = True
    # ... except within the object's footprint grown by this margin (m) and up to the first view's object top
    # + column height (m): the far part of a tall object's interior projects outside the start image and must
    # not become free space (else thin "grasps" appear inside it). None = the original rule.
    first_view_column_margin: float | None = 0.015
    first_view_column_height: float = 0.03
    # ... and that footprint swept this far (m) away from the first camera (horizontally): the object's hidden far
    # side (a box seen from its front) lies there and its top projects outside a low start image. None = no sweep.
    first_view_column_depth: float | None = 0.10
    # pass-through crop relative to the table-top centre (m): x, y half widths; z absolute offsets
    crop_half_xy: tuple[float, float] = (0.25, 0.25)
    crop_z: tuple[float, float] = (-0.145, 0.475)
    # object extraction relative to the table-top centre
    object_half_xy: tuple[float, float] = (0.25, 0.25)
    object_min_height: float = 0.005  # m above the table plane (original: 0.01)
    object_max_height: float = 0.30
    table_method: Literal["histogram", "ransac"] = "histogram"
    table_search: float = 0.03  # table plane searched within +-this of the configured table height, m
    table_inlier: float = 0.005  # m
    ransac_iterations: int = 200
    ransac_max_tilt_deg: float = 10.0
    seed: int = 0


Renderer = Literal["open3d", "pybullet", "convex"]  # convex: open3d, a convex mesh hit by its face planes


@dataclass(frozen=True)
class SimConfig:
    """Scene simulation settings."""

    renderer: Renderer = "open3d"
    settle_steps: int = 480  # pybullet steps at 240 Hz
    gravity: float = -9.81
    friction: float = 1.0


@dataclass(frozen=True)
class AvConfig:
    """Top-level bundle of every setting; `paper()` is the default preset."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    viewsphere: ViewsphereConfig = field(default_factory=ViewsphereConfig)
    table: TableConfig = field(default_factory=TableConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    sim: SimConfig = field(default_factory=SimConfig)

    def with_(self, **kwargs) -> "AvConfig":
        """Copy with some sub-configs replaced."""
        return replace(self, **kwargs)


def paper() -> AvConfig:
    """The "paper" preset (defaults: docs/method.md M0.2)."""
    return AvConfig()


PRESETS = {"paper": paper}
