"""Seed ensembles of Q-networks (beyond the paper; docs/choices.md C31).

A Q-network's greedy policy on objects it was never trained on changes a lot with the training seed alone
(docs/choices.md C29: the same settings give 2.17-2.76 average steps on three benchmark objects). Averaging the
Q-values of several trainings that differ only in their seed, and taking the argmax, is the usual way to cut that
variance without choosing one seed. `DQNEnsemble` does this; its `scores` are the mean Q-values (so the
no-revisit rule, avlib.policies.revisit, ranks them like a single network's).

Registered ensembles (avlib.policies.models.DQN_ENSEMBLES): `<name>` = the trainings of the Q-network `base`
(`dqn` or a DQN_VARIANTS entry) with the listed seeds. The member of seed DQN_SEED is the committed model of
`base` itself (models_dir(base)/dqn.pt); the others live in models_dir(<name>)/seed<S>/dqn.pt. A member whose
recorded seed, settings, episode count or environment differ from the base model's is refused: the ensemble is
exactly "the same training, other seeds". The code version a member was trained with is not compared (for the
committed members no file the training depends on changed between their commits, docs/choices.md C31): retraining
the base model with other code is the user's call, and the study manifest's model hash records it.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from avlib.config import AvConfig
from avlib.policies.base import PolicyError
from avlib.policies.models import (  # member_paths: defined beside the model locations
    DQN_ENSEMBLES,
    DQN_SEED,
    DQN_VARIANTS,
    dqn_train_hint,
    member_paths,
)

if TYPE_CHECKING:
    from avlib.geometry import Viewpoint
    from avlib.perception.state import EnvironmentState
    from avlib.policies.dqn_policy import DQNPolicy

_SAME = ("settings", "episodes", "env")  # metadata every member shares with the base model


def member_hint(name: str, seed: int) -> str:
    """The command that trains the member of `seed` of ensemble `name` into its folder (member_paths)."""
    return dqn_train_hint(DQN_VARIANTS.get(DQN_ENSEMBLES[name][0], ""), dict(member_paths(name))[seed].parent,
                          seed=seed)


def metadata_mismatch(member: DQNPolicy, ref: DQNPolicy) -> list[str]:
    """The metadata keys (settings, episodes, env) in which `member` was trained unlike `ref`: an ensemble's
    members must differ only in their seed."""
    return [k for k in _SAME if member.metadata.get(k) != ref.metadata.get(k)]


class DQNEnsemble:
    """Greedy argmax of the mean Q-values of several DQNPolicy members (greedy only: no epsilon)."""

    def __init__(self, members: Sequence[DQNPolicy], name: str = "dqn_ensemble"):
        if len(members) < 2:
            raise PolicyError(f"an ensemble needs at least 2 Q-networks, got {len(members)}")
        self.members = list(members)
        self.name = name

    def reset(self, seed: int) -> None:
        for m in self.members:
            m.reset(seed)

    def q_values(self, state: EnvironmentState, viewpoint: Viewpoint) -> np.ndarray:
        """(8,) mean of the members' Q-values for `state` seen from `viewpoint`."""
        return np.mean([m.q_values(state, viewpoint) for m in self.members], axis=0)

    def scores(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> np.ndarray:
        return self.q_values(state, path[-1])

    def choose(self, state: EnvironmentState, path: Sequence[Viewpoint]) -> int:
        return int(np.argmax(self.scores(state, path)))


def build_ensemble(name: str, config: AvConfig | None = None, threads: int | None = None) -> DQNEnsemble:
    """The registered ensemble `name` with its members checked (module docstring); missing or mismatched members
    are a PolicyError that says how to train them."""
    from avlib.policies.dqn_policy import DQNPolicy

    paths = member_paths(name)
    missing = [(s, p) for s, p in paths if not p.is_file()]
    if missing:
        raise PolicyError(f"{name} averages the Q-networks of seeds {', '.join(str(s) for s, _ in paths)}; "
                          f"missing {', '.join(str(p) for _, p in missing)}: train "
                          + " and ".join(f"`{member_hint(name, s)}`" for s, _ in missing))
    members = []
    for s, p in paths:
        try:
            members.append(DQNPolicy(config, model=p, threads=threads))
        except PolicyError as exc:  # corrupt or foreign file: say how to retrain this member, not the paper's dqn
            raise PolicyError(f"{name}: the seed-{s} member {p} cannot be used ({str(exc).split('. ')[0]}); "
                              f"retrain it with `{member_hint(name, s)}`") from exc
    seeds = [s for s, _ in paths]
    ref = members[seeds.index(DQN_SEED)] if DQN_SEED in seeds else members[0]
    for (s, p), m in zip(paths, members):
        bad = metadata_mismatch(m, ref)
        if m.metadata.get("seed") != s:
            what = f"it records seed {m.metadata.get('seed')}"
        elif bad:
            what = f"its {', '.join(bad)} differ from those of {ref.model_path}"
        else:
            continue
        raise PolicyError(f"{p} is not the seed-{s} member of {name} ({what}): retrain it with "
                          f"`{member_hint(name, s)}`")
    return DQNEnsemble(members, name)
