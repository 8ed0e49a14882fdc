"""One active-vision episode and the exact BFS (paper §3.4, §4.1): the view cache that renders each viewpoint
once, the loop that asks a policy for the next compass move until a grasp is found or 5 moves are made, and the
breadth-first search over view sets that gives the optimal number of moves. May import avlib.policies,
avlib.grasp, avlib.perception, avlib.sim and the base modules.
"""
from __future__ import annotations

from avlib.episode.bfs import BfsResult, bfs_search, run_bfs_episode
from avlib.episode.engine import (
    EpisodeRecord,
    ViewCache,
    default_synthesizer,
    record_to_row,
    run_episode,
    save_episode_rrd,
)
from avlib.episode.memo import GraspMemo

__all__ = ["EpisodeRecord", "ViewCache", "run_episode", "record_to_row", "save_episode_rrd", "default_synthesizer", "GraspMemo", "BfsResult", "bfs_search", "run_bfs_episode"]
