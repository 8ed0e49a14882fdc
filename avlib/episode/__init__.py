"""One active-vision episode and the exact BFS (paper §3.4, §4.1): the view cache that renders each viewpoint
once, the loop that asks a policy for the next compass move until a grasp is found or 5 moves are made, and the
breadth-first search over view sets that gives the optimal number of moves. May import avlib.policies,
avlib.grasp, avlib.perception, avlib.sim and the base modules.
"""
from __future__ import annotations

from avlib.exports import lazy_exports

# public name -> the submodule that defines it (imported on first use: avlib/exports.py)
_EXPORTS = {
    "EpisodeRecord": "engine", "ViewCache": "engine", "run_episode": "engine", "record_to_row": "engine",
    "save_episode_rrd": "engine", "default_synthesizer": "engine",
    "GraspMemo": "memo",
    "BfsResult": "bfs", "bfs_search": "bfs", "run_bfs_episode": "bfs",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
