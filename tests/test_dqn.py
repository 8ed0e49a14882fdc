"""DQN (avlib.learning.dqn) and the dqn policy (avlib.policies.dqn_policy): learning on a tiny corridor, resumable
training, model files, the missing-model error and identical Q-values after save/load."""
from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from _states import fake_state
from gymnasium import spaces

from avlib.cli import main
from avlib.geometry import Viewpoint
from avlib.learning.dqn import (
    DQNAgent,
    DQNSettings,
    ReplayBuffer,
    save_model,
    train_dqn,
)
from avlib.policies import PolicyError, make_policy
from avlib.policies.models import load_dqn_model as load_model
from avlib.policies.qnetwork import QNetwork

torch.set_num_threads(1)


class Corridor(gym.Env):
    """Cells 0..n-1, start at 0, goal at n-1; action 0 = left (wall at 0), 1 = right; +5 at the goal, -1 per
    other step; truncated after max_steps. The optimum takes n-1 steps."""

    def __init__(self, n: int = 5, max_steps: int = 10):
        self.n, self.max_steps = n, max_steps
        self.observation_space = spaces.Box(0.0, 1.0, (n,), np.float32)
        self.action_space = spaces.Discrete(2)

    def _obs(self):
        o = np.zeros(self.n, np.float32)
        o[self.pos] = 1.0
        return o

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return self._obs(), {}

    def step(self, action):
        self.pos = max(0, self.pos - 1) if int(action) == 0 else self.pos + 1
        self.t += 1
        term = self.pos == self.n - 1
        trunc = (not term) and self.t >= self.max_steps
        return self._obs(), 5.0 if term else -1.0, term, trunc, {"grasp_found": term}


def greedy_rollout(agent, env) -> tuple[int, bool]:
    obs, _ = env.reset(seed=0)
    for k in range(1, 100):
        obs, _, term, trunc, _ = env.step(agent.act(obs, epsilon=0.0))
        if term or trunc:
            return k, term
    return k, False


@pytest.fixture(scope="module")
def corridor_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("corridor")
    agent, rows = train_dqn(Corridor(), episodes=120, seed=0, out_dir=out, log=None, plot=True)
    return agent, rows, out


def test_paper_settings_are_the_default():
    s = DQNSettings()
    assert s.hidden == (128, 128, 128, 128) and s.lr == 0.005 and s.gamma == 0.9
    assert (s.epsilon_start, s.epsilon_decay, s.epsilon_min) == (1.0, 0.996, 0.01)
    assert (s.buffer_size, s.batch_size, s.min_buffer) == (200_000, 64, 64)
    assert s.loss == "mse" and s.target_sync == 0
    q = QNetwork()
    shapes = [tuple(p.shape) for p in q.parameters()]
    assert shapes == [(128, 52), (128,), (128, 128), (128,), (128, 128), (128,), (128, 128), (128,), (8, 128), (8,)]
    assert sum(isinstance(m, torch.nn.ReLU) for m in q.net) == 4 and isinstance(q.net[-1], torch.nn.Linear)


def test_loss_falls_and_greedy_policy_solves_the_corridor(corridor_run):
    agent, rows, _ = corridor_run
    steps, reached = greedy_rollout(agent, Corridor())
    assert reached and steps == 4
    loss = np.array([r["loss"] for r in rows], float)
    loss = loss[np.isfinite(loss)]
    early, late = loss[:20].mean(), loss[-20:].mean()
    assert late < 0.2 * early, (early, late)
    # Q-values approach the discounted returns of the optimal policy: Q(3, right) = 5, Q(2, right) = 3.5
    q3 = agent.q_values(np.eye(5, dtype=np.float32)[3])[0]
    q2 = agent.q_values(np.eye(5, dtype=np.float32)[2])[0]
    assert abs(q3[1] - 5.0) < 0.5 and abs(q2[1] - 3.5) < 0.6
    # epsilon decays x0.996 per learning step from 1.0 (learning starts once 64 transitions are stored)
    assert agent.epsilon == pytest.approx(max(0.01, 0.996 ** agent.learn_steps))
    assert agent.buffer.n == sum(r["steps"] for r in rows) and agent.learn_steps == agent.buffer.n - 63


def test_training_outputs(corridor_run):
    agent, _, out = corridor_run
    assert {p.name for p in out.iterdir()} == {"dqn.pt", "dqn.json", "learning_curve.csv", "learning_curve.png"}
    with open(out / "learning_curve.csv") as f:
        curve = list(csv.DictReader(f))
    assert len(curve) == 120 and list(curve[0])[:5] == ["episode", "return", "steps", "epsilon", "loss"]
    meta = json.loads((out / "dqn.json").read_text())
    assert meta["episodes"] == 120 and meta["settings"]["gamma"] == 0.9 and "torch" in meta["versions"]
    from avlib.study.store import code_commit

    assert meta["versions"]["git"] == code_commit()  # the commit that trained it ("unknown" outside git)
    assert meta["wall_time_s"] > 0 and meta["obs_dim"] == 5 and meta["n_actions"] == 2
    q, meta2 = load_model(out / "dqn.pt")  # the trained model round-trips (weights_only loading)
    assert meta2 == meta
    x = torch.eye(5)
    with torch.no_grad():
        assert torch.equal(q(x), agent.q(x))


def test_truncation_is_not_terminal_and_target_uses_same_network():
    agent = DQNAgent(3, 2, DQNSettings(hidden=(8,), min_buffer=1, batch_size=4, fit_batch=4), seed=0)
    env = Corridor(n=3, max_steps=1)
    obs, _ = env.reset()
    obs2, r, term, trunc, _ = env.step(0)
    assert trunc and not term
    agent.remember(obs, 0, r, obs2, term)
    assert agent.buffer.done[0] == 0.0
    # the loss of the learning step: y = r + 0.9 max_a Q(s', a) from the SAME network (not terminal), squared
    # error on the taken action averaged over all outputs (Keras: the other targets equal the prediction)
    with torch.no_grad():
        q_s, q_s2 = agent.q(torch.as_tensor(obs[None]))[0], agent.q(torch.as_tensor(obs2[None]))[0]
    y = r + 0.9 * float(q_s2.max())
    assert agent.learn() == pytest.approx((float(q_s[0]) - y) ** 2 / 2, rel=1e-5)
    assert agent.epsilon == pytest.approx(0.996)
    # a terminal transition bootstraps nothing
    agent2 = DQNAgent(3, 2, DQNSettings(hidden=(8,), min_buffer=1, batch_size=4, fit_batch=4), seed=0)
    agent2.remember(obs, 1, 5.0, obs2, True)
    with torch.no_grad():
        q1 = float(agent2.q(torch.as_tensor(obs[None]))[0, 1])
    assert agent2.learn() == pytest.approx((q1 - 5.0) ** 2 / 2, rel=1e-5)


def test_resume_gives_the_same_result_as_an_uninterrupted_run(tmp_path):
    settings = DQNSettings(hidden=(16, 16))
    a_full, rows_full = train_dqn(Corridor(), episodes=30, seed=3, out_dir=tmp_path / "full", settings=settings,
                                  log=None, plot=False)
    part = tmp_path / "part"
    train_dqn(Corridor(), episodes=20, seed=3, out_dir=part, settings=settings, checkpoint_every=10,
              keep_checkpoint=True, log=None, plot=False)
    assert (part / "checkpoint.pt").exists()
    a_res, rows_res = train_dqn(Corridor(), episodes=30, seed=3, out_dir=part, settings=settings, log=None,
                                plot=False)
    assert not (part / "checkpoint.pt").exists()
    assert [r["return"] for r in rows_res] == [r["return"] for r in rows_full]
    for p, q in zip(a_full.q.parameters(), a_res.q.parameters()):
        assert torch.equal(p, q)


def test_options_target_network_and_huber():
    agent = DQNAgent(5, 2, DQNSettings(hidden=(16,), target_sync=5, loss="huber"), seed=0)
    env = Corridor()
    obs, _ = env.reset()
    for _ in range(80):
        a = agent.act(obs)
        obs2, r, term, trunc, _ = env.step(a)
        agent.remember(obs, a, r, obs2, term)
        agent.learn()
        obs = obs2
        if term or trunc:
            obs, _ = env.reset()
    assert agent.target is not None and agent.learn_steps == 80 - 63
    with pytest.raises(ValueError, match="loss"):
        DQNSettings(loss="l1")


def test_double_dqn_values_the_online_argmax_with_the_target_network():
    st = DQNSettings(hidden=(8,), min_buffer=1, batch_size=4, fit_batch=4, target_sync=1000, double=True,
                     epsilon_start=0.0)
    agent = DQNAgent(3, 2, st, seed=0)
    with torch.no_grad():  # make the two networks disagree: the target's output is the online one, negated
        agent.target.load_state_dict(agent.q.state_dict())
        *_, w, b = agent.target.parameters()
        w.neg_()
        b.neg_()
    obs, obs2 = np.array([1.0, 0.0, 0.0], np.float32), np.array([0.0, 1.0, 0.0], np.float32)
    agent.remember(obs, 0, -1.0, obs2, False)
    with torch.no_grad():
        q_s = agent.q(torch.as_tensor(obs[None]))[0]
        a_star = int(agent.q(torch.as_tensor(obs2[None]))[0].argmax())
        t2 = agent.target(torch.as_tensor(obs2[None]))[0]
    assert float(t2[a_star]) < float(t2.max())  # so plain DQN's target would differ
    y = -1.0 + 0.9 * float(t2[a_star])  # not max(t2): the online network chose the action
    assert agent.learn() == pytest.approx((float(q_s[0]) - y) ** 2 / 2, rel=1e-5)
    with pytest.raises(ValueError, match="target network"):
        DQNSettings(double=True)


def test_replay_buffer_ring_and_sampling():
    b = ReplayBuffer(3, 2)
    for i in range(5):
        b.add(np.full(2, i), i % 2, float(i), np.full(2, i + 1), i == 4)
    assert len(b) == 3 and b.n == 5
    s, _, r, _, _ = b.sample(np.random.default_rng(0), 50)
    assert set(r.tolist()) <= {2.0, 3.0, 4.0} and s.shape == (50, 2)


# ---- model files and the policy --------------------------------------------------------------------------------
def test_missing_model_gives_clear_error(tmp_path, monkeypatch):
    with pytest.raises(PolicyError) as e:
        make_policy("dqn", model=tmp_path / "nope" / "dqn.pt")
    msg = str(e.value)
    assert "python -m avlib train dqn --episodes 1300 --seed 1" in msg and str(tmp_path / "nope" / "dqn.pt") in msg
    monkeypatch.setenv("AVLIB_MODELS", str(tmp_path / "models"))
    with pytest.raises(PolicyError) as e:
        make_policy("dqn")
    assert str(tmp_path / "models" / "dqn" / "dqn.pt") in str(e.value) and "AVLIB_MODELS" in str(e.value)


def test_saved_then_loaded_model_gives_identical_q_values(tmp_path, monkeypatch):
    torch.manual_seed(1)
    q = QNetwork(52, 8)
    save_model(tmp_path / "dqn" / "dqn.pt", q, {"episodes": 0})
    q2, meta = load_model(tmp_path / "dqn" / "dqn.pt")
    x = torch.randn(16, 52)
    with torch.no_grad():
        assert torch.equal(q(x), q2(x))
    assert meta["hidden"] == [128] * 4
    monkeypatch.setenv("AVLIB_MODELS", str(tmp_path))
    pol = make_policy("dqn")  # found through AVLIB_MODELS
    state, vp = fake_state(), Viewpoint(180.0, 180 / 7)
    from avlib.policies.haf import haf_observation

    obs = haf_observation(state, vp)
    assert obs.shape == (52,) and obs.dtype == np.float32
    with torch.no_grad():
        expect = q(torch.from_numpy(obs[None]))[0].numpy()
    assert np.array_equal(pol.q_values(state, vp), expect)
    pol.reset(0)
    assert pol.choose(state, [Viewpoint(180.0, 45.0), vp]) == int(np.argmax(expect))
    # the model= keyword accepts the file or its folder; epsilon 1.0 always explores
    assert make_policy("dqn", model=tmp_path / "dqn").model_path == tmp_path / "dqn" / "dqn.pt"
    eps = make_policy("dqn", model=tmp_path / "dqn" / "dqn.pt", epsilon=1.0)
    eps.reset(5)
    assert {eps.choose(state, [vp]) for _ in range(60)} == set(range(8))


def test_repeated_greedy_decisions_are_the_argmax(tmp_path):
    """The default (epsilon 0) policy decides greedily and statelessly: the same state gives the argmax of its
    Q-values every time. (Decision time is measured by benchmarks/learned.py, not asserted in a test.)"""
    save_model(tmp_path / "dqn.pt", QNetwork(52, 8), {})
    pol = make_policy("dqn", model=tmp_path / "dqn.pt")
    state, path = fake_state(), [Viewpoint(180.0, 180 / 7)]
    pol.reset(0)
    best = int(np.argmax(pol.q_values(state, path[-1])))
    assert [pol.choose(state, path) for _ in range(50)] == [best] * 50


def test_cli_rejects_bad_arguments(capsys):
    assert main(["train", "dqn", "--episodes", "0"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err
    assert main(["train", "dqn", "--objects", "no_such_object", "--episodes", "1"]) == 2
    assert "no_such_object" in capsys.readouterr().err


def test_the_double_dqn_variant_says_how_to_train_its_missing_model(tmp_path, monkeypatch):
    from avlib.policies import PolicyError, make_policy

    monkeypatch.setenv("AVLIB_MODELS", str(tmp_path))
    with pytest.raises(PolicyError,
                       match="train dqn --episodes 1300 --seed 1 --target-sync 100 --double --huber --out"):
        make_policy("dqn_double")
