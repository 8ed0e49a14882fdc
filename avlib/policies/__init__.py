"""Viewpoint policies: baselines (random, brick; BFS lives in avlib.episode.bfs), heuristics, learned policies,
and the registry that builds any of them by name.

Built-in names are the paper's nine (`POLICY_NAMES`). A researcher's own policy is added with
`register_policy(name, factory)`; modules listed in the environment variable AVLIB_POLICY_MODULES (comma-separated
module names) are imported on the registry's first use, so that a module that registers its policies when imported
makes them known everywhere, including in the benchmark's spawned worker processes (docs/extending.md).
"""
from __future__ import annotations

import importlib
import os
import re
from typing import Callable

from avlib.config import AvConfig
from avlib.policies.base import BrickPolicy, Decision, Policy, PolicyError, RandomPolicy
from avlib.policies.models import (  # re-exported: defined beside the model locations
    DQN_ENSEMBLES,
    DQN_VARIANTS,
    NR_SUFFIX,
    SSL_KINDS,
    SSL_MULTI_KINDS,
)

POLICY_NAMES: tuple[str, ...] = ("random", "brick", "bfs", "heuristic2d", "heuristic3d", "infogain", "pca_lda",
                                 "pca_lr", "dqn")
POLICY_MODULES_ENV = "AVLIB_POLICY_MODULES"
#: a registered name: letters, digits, '_', '-', '.', starting with a letter or digit (no ',' or '|': separators
#: of the command line's lists and of task keys "object|pose|policy")
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*")

_REGISTERED: dict[str, Callable[..., Policy]] = {}
_IMPORTED: set[str] = set()  # modules of AVLIB_POLICY_MODULES imported by this process


def _builtins() -> dict[str, Callable[..., Policy]]:
    reg: dict[str, Callable[..., Policy]] = {"random": RandomPolicy, "brick": BrickPolicy}
    from avlib.policies.heuristics import Heuristic2D, Heuristic3D, InfoGain

    reg.update(heuristic2d=Heuristic2D, heuristic3d=Heuristic3D, infogain=InfoGain)

    reg.update(pca_lda=_learned("pca_lda"), pca_lr=_learned("pca_lr"), dqn=_learned("dqn"))
    return reg


def _learned(kind: str) -> Callable[..., Policy]:
    """The factory of a learned policy: the DQN, or a self-supervised pipeline of `kind` (models load lazily)."""
    def build(config: AvConfig | None = None, **kwargs) -> Policy:
        if kind == "dqn":
            from avlib.policies.dqn_policy import DQNPolicy

            return DQNPolicy(config, **kwargs)
        from avlib.policies.learned import PCAPolicy

        return PCAPolicy(kind, config, **kwargs)
    build.__qualname__ = f"learned_{kind}"  # module-level name: re-registering after a reload is recognised
    return build


def _ref(factory: Callable) -> str:
    """"module:qualname" of a class or function; the repr of anything else (a functools.partial, ...)."""
    qual = getattr(factory, "__qualname__", None)
    return f"{getattr(factory, '__module__', '?')}:{qual}" if qual else repr(factory)


def _same_factory(a: Callable, b: Callable) -> bool:
    """The same object, or the same module-level class/function (its module imported twice or reloaded)."""
    return a is b or ("<" not in getattr(a, "__qualname__", "<") and _ref(a) == _ref(b))


def load_policy_modules() -> None:
    """Import the modules named in $AVLIB_POLICY_MODULES that this process has not imported yet (each registers
    its policies when imported); a module that cannot be imported is a PolicyError naming it."""
    for mod in (m.strip() for m in os.environ.get(POLICY_MODULES_ENV, "").split(",")):
        if mod and mod not in _IMPORTED:
            try:
                importlib.import_module(mod)
            except Exception as exc:
                raise PolicyError(f"{POLICY_MODULES_ENV} lists {mod!r}, which cannot be imported "
                                  f"({type(exc).__name__}: {exc}); fix the module or its name, or make it importable "
                                  "(install it, or add its folder to PYTHONPATH)") from exc
            _IMPORTED.add(mod)


def register_policy(name: str, factory: Callable[..., Policy], *, replace: bool = False) -> None:
    """Make `make_policy(name, config, **kwargs)` return `factory(config, **kwargs)` (a Policy).

    `name` matches NAME_PATTERN and is none of POLICY_NAMES. Registering a name again with a factory of the same
    module and qualified name (a module imported twice or reloaded) replaces it silently; another factory needs
    `replace=True`. Registrations live in this process only: for the "process" and "ray" executors, register
    from a module listed in $AVLIB_POLICY_MODULES (docs/extending.md)."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise PolicyError(f"bad policy name {name!r}: use letters, digits, '_', '-' or '.', starting with a letter or "
                          "digit (',' separates command-line lists and '|' the fields of a task key)")
    if name in POLICY_NAMES:
        raise PolicyError(f"{name!r} is a built-in policy ({', '.join(POLICY_NAMES)}); register yours under another "
                          "name")
    if not callable(factory):
        raise PolicyError(f"the factory of policy {name!r} must be callable as factory(config, **kwargs) -> Policy; "
                          f"got {type(factory).__name__}")
    old = _REGISTERED.get(name)
    if old is not None and not _same_factory(old, factory) and not replace:
        raise PolicyError(f"policy {name!r} is already registered ({_ref(old)}); pass replace=True to replace it "
                          f"with {_ref(factory)}, or choose another name")
    _REGISTERED[name] = factory


def unregister_policy(name: str) -> None:
    """Forget a registered policy (no error if it is not registered; built-ins cannot be removed)."""
    if name in POLICY_NAMES:
        raise PolicyError(f"{name!r} is a built-in policy and cannot be unregistered")
    _REGISTERED.pop(name, None)


def available_policies() -> tuple[str, ...]:
    """Every name make_policy or the benchmark accepts: POLICY_NAMES (bfs included), then the registered names in
    registration order (after importing the modules of $AVLIB_POLICY_MODULES)."""
    load_policy_modules()
    return POLICY_NAMES + tuple(n for n in _REGISTERED if n not in POLICY_NAMES)


def make_policy(name: str, config: AvConfig | None = None, **kwargs) -> Policy:
    """Build a step-wise policy by name (BFS is a search, see avlib.episode.bfs); clear error for unknown names.

    Built-in names first, then registered ones (register_policy, $AVLIB_POLICY_MODULES). A registered policy's
    instance gets `name` as its `name` attribute if it reports another one, so records carry the registered name."""
    if name == "bfs":
        raise PolicyError("bfs is a search over the simulator, not a step-wise policy: use avlib.episode.bfs.bfs_search "
                          "(the episode and bench commands do this for --policy bfs)")
    builtins = _builtins()
    if name in builtins:
        return builtins[name](config, **kwargs)
    load_policy_modules()
    if name not in _REGISTERED:
        known = ", ".join(available_policies())
        raise PolicyError(f"unknown policy {name!r}; policies: {known}. Add your own with register_policy(); "
                          "for the command line and for worker processes (process and ray executors), list the "
                          f"module that registers it in {POLICY_MODULES_ENV}=module[,module] (docs/extending.md)")
    policy = _REGISTERED[name](config, **kwargs)
    if not isinstance(policy, Policy):
        raise PolicyError(f"the factory of policy {name!r} ({_ref(_REGISTERED[name])}) returned "
                          f"{type(policy).__name__}, which lacks the Policy interface (name, reset(seed), "
                          "choose(state, path)); see avlib.policies.base")
    if getattr(policy, "name", None) != name:
        policy.name = name
    return policy


def _dqn_variant(name: str) -> Callable[..., Policy]:
    """The factory of a DQN_VARIANTS policy: DQNPolicy on models_dir(name) unless `model=` is given."""
    def build(config: AvConfig | None = None, model=None, **kwargs) -> Policy:
        from avlib.paths import models_dir
        from avlib.policies.dqn_policy import DQNPolicy
        from avlib.policies.models import dqn_model_path, dqn_train_hint

        if model is None:
            model = models_dir(name)
            if not dqn_model_path(model).is_file():
                raise PolicyError(f"no trained model for {name} at {dqn_model_path(model)}: train it with "
                                  f"`{dqn_train_hint(DQN_VARIANTS[name], model)}`")
        return DQNPolicy(config, model=model, **kwargs)
    build.__qualname__ = f"dqn_variant_{name}"
    return build


def _dqn_ensemble(name: str) -> Callable[..., Policy]:
    """The factory of a DQN_ENSEMBLES policy (avlib.policies.ensemble)."""
    def build(config: AvConfig | None = None, threads: int | None = None, **kwargs) -> Policy:
        from avlib.policies.ensemble import build_ensemble

        if kwargs:
            raise PolicyError(f"{name} is a greedy seed ensemble and takes only threads= (got "
                              f"{', '.join(sorted(kwargs))}): for epsilon-greedy play or another model file use "
                              f"{DQN_ENSEMBLES[name][0]}, for the no-revisit rule {name}{NR_SUFFIX}")
        return build_ensemble(name, config, threads=threads)
    build.__qualname__ = f"dqn_ensemble_{name}"
    return build


# beyond the paper's nine: the self-supervised policies trained on every direction that works (avlib.learning.fitting),
# a Q-network trained with a target network, double DQN and the Huber loss, and seed ensembles of Q-networks
for _kind in SSL_MULTI_KINDS:
    register_policy(_kind, _learned(_kind))
for _name in DQN_VARIANTS:
    register_policy(_name, _dqn_variant(_name))
for _name in DQN_ENSEMBLES:
    register_policy(_name, _dqn_ensemble(_name))

#: the learned policies that also come with the no-revisit rule, as "<name>_nr" (avlib.policies.revisit)
NO_REVISIT: tuple[str, ...] = (*SSL_KINDS, "dqn", *SSL_MULTI_KINDS, *DQN_VARIANTS, *DQN_ENSEMBLES)


def _no_revisit(inner: str) -> Callable[..., Policy]:
    """The factory of "<inner>_nr": `inner` (built with the same keywords) under the no-revisit rule."""
    def build(config: AvConfig | None = None, min_sep_deg: float | None = None, **kwargs) -> Policy:
        from avlib.policies.revisit import NoRevisit

        if (inner == "dqn" or inner in DQN_VARIANTS) and float(kwargs.get("epsilon") or 0.0) > 0.0:
            raise PolicyError(f"{inner}{NR_SUFFIX} ranks the greedy Q-values; epsilon-greedy exploration is not "
                              f"supported with the no-revisit rule (use {inner} with epsilon=...)")
        return NoRevisit(make_policy(inner, config, **kwargs), config, min_sep_deg)
    build.__qualname__ = f"no_revisit_{inner}"
    return build


for _name in NO_REVISIT:
    register_policy(_name + NR_SUFFIX, _no_revisit(_name))


__all__ = ["Policy", "Decision", "PolicyError", "RandomPolicy", "BrickPolicy", "make_policy", "POLICY_NAMES",
           "NO_REVISIT", "DQN_ENSEMBLES", "DQN_VARIANTS", "NR_SUFFIX", "POLICY_MODULES_ENV", "register_policy", "unregister_policy",
           "available_policies", "load_policy_modules"]
