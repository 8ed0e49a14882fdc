"""Viewpoint policies: baselines (random, brick; BFS lives in avlib.episode.bfs), heuristics, learned policies."""
from __future__ import annotations

from typing import Callable

from avlib.config import AvConfig
from avlib.policies.base import BrickPolicy, Decision, Policy, PolicyError, RandomPolicy

POLICY_NAMES: tuple[str, ...] = ("random", "brick", "bfs", "heuristic2d", "heuristic3d", "infogain", "pca_lda",
                                 "pca_lr", "dqn")


def _registry() -> dict[str, Callable[..., Policy]]:
    reg: dict[str, Callable[..., Policy]] = {"random": RandomPolicy, "brick": BrickPolicy}
    from avlib.policies.heuristics import Heuristic2D, Heuristic3D, InfoGain

    reg.update(heuristic2d=Heuristic2D, heuristic3d=Heuristic3D, infogain=InfoGain)

    def learned(kind: str) -> Callable[..., Policy]:
        def build(config: AvConfig | None = None, **kwargs) -> Policy:
            if kind == "dqn":
                from avlib.policies.dqn_policy import DQNPolicy

                return DQNPolicy(config, **kwargs)
            from avlib.policies.learned import PCAPolicy

            return PCAPolicy(kind, config, **kwargs)
        return build

    reg.update(pca_lda=learned("pca_lda"), pca_lr=learned("pca_lr"), dqn=learned("dqn"))
    return reg


def make_policy(name: str, config: AvConfig | None = None, **kwargs) -> Policy:
    """Build a step-wise policy by name (BFS is a search, see avlib.episode.bfs); clear error for unknown names."""
    reg = _registry()
    if name == "bfs":
        raise PolicyError("bfs is a search over the simulator, not a step-wise policy: use avlib.episode.bfs.bfs_search "
                          "(the episode and bench commands do this for --policy bfs)")
    if name not in reg:
        known = ", ".join(POLICY_NAMES)
        hint = " (not implemented yet in this version)" if name in POLICY_NAMES else ""
        raise PolicyError(f"unknown policy {name!r}{hint}; policies: {known}")
    return reg[name](config, **kwargs)


__all__ = ["Policy", "Decision", "PolicyError", "RandomPolicy", "BrickPolicy", "make_policy", "POLICY_NAMES"]
