"""An example of a researcher's own policy, "unexplored_side", registered when this module is imported
(docs/extending.md walks through it; tests/test_extending.py runs it through `bench`).

Idea: look from the side where the unknown space is. Frames and units: world frame (z up), metres for points;
viewpoints are (azimuth, polar) in degrees on the viewsphere (avlib.geometry). `state.object_points` (N,3) and
`state.unexplored_points` (M,3) are world metres. Only the unexplored points that matter count: above the table top
(`state.table_height`, m; no valid viewpoint, polar <= 85 deg, sees below it) and within `frontier` (m, default
0.02) of the fused object cloud, where the object's unseen faces are (the far shadow of the object would otherwise
dominate).

    AVLIB_POLICY_MODULES=avlib.policies.examples python -m avlib bench --objects prism_10x8x4 --poses 2 \\
        --policies bfs,unexplored_side --out results/tmp_example
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np
from scipy.spatial import cKDTree

from avlib.config import AvConfig, paper
from avlib.geometry import Viewpoint, is_valid, move, unit_vector_from_angles
from avlib.policies import register_policy

if TYPE_CHECKING:
    from avlib.perception.state import EnvironmentState


class UnexploredSide:
    """Move to the neighbouring viewpoint (one 20 deg compass move, N..NW) that lies most on the side of the
    unexplored space: score(d) = e_r(move(current, d)) . u, with e_r the unit vector from the viewsphere centre to
    the candidate camera and u the mean of the unit vectors from the object centroid to the counted unexplored points
    (module docstring). The first maximum among valid moves wins; NE (as brick) when there is nothing to score.
    Deterministic: it draws no random numbers, so every seed gives the same choices."""

    name = "unexplored_side"

    def __init__(self, config: AvConfig | None = None, frontier: float = 0.02):
        self.config, self.frontier = config, frontier

    def reset(self, seed: int) -> None:
        pass

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> int:
        sphere = (self.config or getattr(state, "config", None) or paper()).viewsphere
        obj = np.asarray(state.object_points, float).reshape(-1, 3)
        unknown = np.asarray(state.unexplored_points, float).reshape(-1, 3)
        if len(obj) == 0 or len(unknown) == 0:
            return 1
        near = cKDTree(obj).query(unknown, distance_upper_bound=self.frontier)[0] < self.frontier
        unknown = unknown[near & (unknown[:, 2] > state.table_height)]
        if len(unknown) == 0:
            return 1
        d = unknown - obj.mean(axis=0)
        u = (d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)).mean(axis=0)
        candidates = [move(path[-1], k, sphere.step_deg) for k in range(8)]
        scores = [float(unit_vector_from_angles(v.azimuth, v.polar) @ u) if is_valid(v, sphere) else -np.inf
                  for v in candidates]
        return int(np.argmax(scores))


register_policy(UnexploredSide.name, UnexploredSide)
