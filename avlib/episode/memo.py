"""Grasp synthesis memoised by the set of views.

The fused state depends only on the set of views it was built from (avlib.perception.state), so so does the
grasp synthesised on it: BFS and the self-supervised data generator, which revisit the same view sets along
different paths, run the synthesiser once per set.
"""
from __future__ import annotations

from typing import Callable

from avlib.grasp.synthesis import Grasp
from avlib.perception.state import EnvironmentState

ViewSet = frozenset  # of Viewpoint.key() tuples (azimuth, polar) in degrees
Synthesizer = Callable[[EnvironmentState], Grasp | None]  # grasp synthesis as a function of the fused state


class GraspMemo:
    """`grasp(keys, state)`: the synthesiser's result for the view set `keys`, computed on the first request."""

    def __init__(self, synthesizer: Synthesizer):
        self.synthesizer = synthesizer
        self.results: dict[ViewSet, Grasp | None] = {}

    def __len__(self) -> int:
        """Syntheses run so far (distinct view sets)."""
        return len(self.results)

    def __contains__(self, keys: ViewSet) -> bool:
        return keys in self.results

    def grasp(self, keys: ViewSet, state: EnvironmentState | Callable[[], EnvironmentState]) -> Grasp | None:
        """The grasp (or None) of the view set `keys`; `state` is its fused state, or a function that builds it
        (called only when `keys` is new)."""
        if keys not in self.results:
            self.results[keys] = self.synthesizer(state() if callable(state) else state)
        return self.results[keys]
