"""View-set grasp oracles and a render-free view cache for the BFS and episode tests (tests/test_episode.py).

An oracle is a synthesizer (state -> grasp or None) that looks only at `state.viewpoints`, so the minimal number
of moves it needs is a fact of the viewsphere geometry, known without running BFS: every move is a 20 deg
great-circle arc, so after k moves the camera is at most 20 k deg (angle at the sphere centre) from the start.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from avlib.config import paper
from avlib.geometry import Viewpoint, unit_vector_from_angles


@dataclass
class FakeGrasp:
    quality: float = 170.0
    width: float = 0.05

    def to_json(self):
        return {"quality": self.quality, "width": self.width}


def angle_deg(a: Viewpoint, b: Viewpoint) -> float:
    """Angle between two viewpoints seen from the viewsphere centre (deg)."""
    c = float(unit_vector_from_angles(a.azimuth, a.polar) @ unit_vector_from_angles(b.azimuth, b.polar))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


class FarViewOracle:
    """A grasp iff some view is more than `min_angle_deg` from `start` (angle at the sphere centre).

    With 20 deg moves, k moves reach at most 20 k deg: min_angle 85 needs exactly 5 moves (4 reach at most 80 deg,
    5 straight on reach 100) and min_angle 105 cannot be met within 5. Records the largest view set (distinct
    viewpoints) it was asked about.
    """

    def __init__(self, start: Viewpoint, min_angle_deg: float):
        self.start, self.min_angle = start, min_angle_deg
        self.largest_view_set = 0
        self.calls = 0
        self._angle: dict[tuple[float, float], float] = {}

    def satisfied_by(self, viewpoints) -> bool:
        for v in viewpoints:
            k = v.key()
            if k not in self._angle:
                self._angle[k] = angle_deg(self.start, v)
            if self._angle[k] > self.min_angle:
                return True
        return False

    def __call__(self, state):
        self.calls += 1
        self.largest_view_set = max(self.largest_view_set, len({v.key() for v in state.viewpoints}))
        return FakeGrasp() if self.satisfied_by(state.viewpoints) else None


def seen_from_three_sides(state):
    """A grasp iff the views (polar >= 10 deg, where the azimuth means something) come from at least three of
    the four azimuth quadrants: the object has been looked at from three sides."""
    quadrants = {int(v.azimuth % 360.0 // 90.0) for v in state.viewpoints if v.polar >= 10.0}
    return FakeGrasp() if len(quadrants) >= 3 else None


@dataclass(frozen=True)
class ViewSetState:
    """The part of an EnvironmentState a view-set oracle reads."""

    viewpoints: tuple


class ViewSetCache:
    """Stands in for avlib.episode.ViewCache in bfs_search when the synthesizer is a view-set oracle: states are
    just the viewpoints, nothing is rendered. A 5-move BFS visits tens of thousands of distinct viewpoints (moves
    do not close up on a grid), far too many to render."""

    def __init__(self, config=None):
        self.config = config or paper()
        self.views: dict[tuple[float, float], Viewpoint] = {}

    def start_state(self, start: Viewpoint) -> ViewSetState:
        self.views[start.key()] = start
        return ViewSetState((start,))

    def add(self, state: ViewSetState, vp: Viewpoint) -> ViewSetState:
        self.views[vp.key()] = vp
        return ViewSetState(state.viewpoints + (vp,))
