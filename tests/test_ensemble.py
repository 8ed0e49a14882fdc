"""Seed ensembles of Q-networks (avlib.policies.ensemble): the mean of the members' Q-values, members checked."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from _states import fake_state

from avlib.geometry import Viewpoint
from avlib.learning.dqn import save_model
from avlib.policies import PolicyError, make_policy
from avlib.policies.dqn_policy import DQNPolicy
from avlib.policies.ensemble import DQNEnsemble, member_paths
from avlib.policies.models import DQN_ENSEMBLES, DQN_SEED, model_files
from avlib.policies.qnetwork import QNetwork

NAME = "dqn_double_ens"
META = {"settings": {"loss": "huber", "double": True, "target_sync": 100}, "episodes": 1300,
        "env": {"objects": ["prism_6x6x6"]}}


def _write_members(root, seeds=None, meta=None) -> list:
    """Random Q-networks saved where the ensemble looks for its members (root = $AVLIB_MODELS)."""
    out = []
    for s, path in member_paths(NAME):
        if seeds is not None and s not in seeds:
            continue
        torch.manual_seed(100 + s)
        save_model(path, QNetwork(52, 8), {**META, "seed": s, **(meta or {}).get(s, {})})
        out.append(path)
    return out


@pytest.fixture
def models(tmp_path, monkeypatch):
    monkeypatch.setenv("AVLIB_MODELS", str(tmp_path))
    return tmp_path


def test_registered_ensemble_repeats_the_committed_model_with_other_seeds(models):
    base, seeds = DQN_ENSEMBLES[NAME]
    paths = dict(member_paths(NAME))
    assert DQN_SEED in seeds and paths[DQN_SEED] == models / base / "dqn.pt"
    assert all(paths[s] == models / NAME / f"seed{s}" / "dqn.pt" for s in seeds if s != DQN_SEED)


def test_ensemble_scores_are_the_mean_q_values_and_it_picks_their_argmax(models):
    _write_members(models)
    ens = make_policy(NAME)
    singles = [DQNPolicy(model=p) for _, p in member_paths(NAME)]
    state, path = fake_state(3), [Viewpoint(180.0, 180 / 7)]
    q = np.array([m.q_values(state, path[-1]) for m in singles])
    assert not np.allclose(q[0], q[1])  # the members differ
    np.testing.assert_allclose(ens.scores(state, path), q.mean(axis=0), rtol=1e-6)
    assert ens.choose(state, path) == int(np.argmax(q.mean(axis=0)))
    assert ens.name == NAME and make_policy(NAME + "_nr").name == NAME + "_nr"


def test_missing_member_says_which_seed_and_how_to_train_it(models):
    _write_members(models, seeds={DQN_SEED})
    with pytest.raises(PolicyError) as e:
        make_policy(NAME)
    msg = str(e.value)
    assert str(models / NAME / "seed0" / "dqn.pt") in msg and "--seed 0" in msg and "--double" in msg
    assert str(models / NAME / "seed0") in msg.split("--out", 1)[1]
    with pytest.raises(PolicyError) as e:  # the paper-setting ensemble's members train without the options
        make_policy("dqn_ens")
    assert "--seed 0" in str(e.value) and "--double" not in str(e.value)


@pytest.mark.parametrize("meta, why", [({0: {"seed": 5}}, "records seed 5"),
                                       ({2: {"episodes": 200}}, "episodes differ"),
                                       ({0: {"settings": {"loss": "mse"}}}, "settings differ"),
                                       ({2: {"env": {"objects": ["gasket"]}}}, "env differ")])
def test_member_of_another_training_is_refused(models, meta, why):
    _write_members(models, meta=meta)
    with pytest.raises(PolicyError, match=why):
        make_policy(NAME)


def test_corrupt_member_says_how_to_retrain_that_member(models):
    paths = _write_members(models)
    paths[0].write_bytes(b"not a model")
    with pytest.raises(PolicyError, match=r"seed-0 member .*--seed 0 .*--double"):
        make_policy(NAME)


def test_ensemble_takes_no_epsilon_and_needs_two_members(models):
    _write_members(models)
    for name in (NAME, NAME + "_nr"):
        with pytest.raises(PolicyError, match="epsilon"):
            make_policy(name, epsilon=0.1)
    with pytest.raises(PolicyError, match="takes only threads"):
        make_policy(NAME, min_sep_deg=5.0)
    assert len(make_policy(NAME + "_nr", threads=1, min_sep_deg=5.0).inner.members) == 3
    with pytest.raises(PolicyError, match="at least 2"):
        DQNEnsemble([make_policy("dqn_double")])


def test_provenance_hash_changes_with_any_member(models):
    paths = _write_members(models)
    before = model_files([NAME, NAME + "_nr"])
    assert before[NAME] == before[NAME + "_nr"] and before[NAME]["path"].count(";") == len(paths) - 1
    torch.manual_seed(7)
    save_model(paths[-1], QNetwork(52, 8), {**META, "seed": 2})
    assert model_files([NAME])[NAME]["sha256"] != before[NAME]["sha256"]


def test_metadata_mismatch_names_what_differs_besides_the_seed(models):
    from avlib.policies.ensemble import metadata_mismatch

    paths = _write_members(models, meta={2: {"episodes": 200, "env": {"objects": ["gasket"]}}})
    a, b, c = (DQNPolicy(model=p) for p in paths)
    assert metadata_mismatch(b, a) == []  # seeds 0 and 1 differ only in their seed
    assert metadata_mismatch(c, a) == ["episodes", "env"]
