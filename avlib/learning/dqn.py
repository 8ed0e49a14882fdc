"""Deep Q-learning of a viewpoint policy (paper 4.3.2; docs/method.md M4.9), for any gymnasium env with a
flat Box observation and a Discrete action space (the paper's: avlib.learning.gym_env.ActiveVisionEnv, 52 -> 8).

The paper's setting is the default (`DQNSettings()`):
- network: MLP obs -> 128 -> 128 -> 128 -> 128 -> n_actions, ReLU, linear output; Glorot-uniform weights and zero
  biases (Keras Dense defaults);
- loss MSE, Adam lr 0.005 (Keras' epsilon 1e-7), gamma 0.9;
- epsilon-greedy: a random action iff rand < epsilon; epsilon starts at 1.0 and is multiplied by 0.996 after
  every learning step once the replay buffer holds >= 64 transitions, floor 0.01;
- replay buffer 200 000 transitions; each environment step stores (s, a, r, s', done) and makes one learning step:
  64 transitions sampled uniformly WITH replacement; targets are computed once, before fitting, with the SAME
  network (no target network): y = r + gamma * max_a' Q(s', a') * (1 - done). As in the original's Keras code
  the regression target of the other 7 actions is the network's own prediction (zero error), so the loss is the
  MSE over all outputs, and the 64 samples are fitted in shuffled mini-batches of 32 (Keras' default fit batch:
  2 gradient steps per learning step; `fit_batch=64` gives one);
- the step-limit truncation is not stored as terminal (done = terminated only).
Options (not the paper's): `target_sync=K` > 0 uses a target network copied every K learning steps;
`loss="huber"` uses the Huber (smooth L1) loss; `double=True` (with a target network) is double DQN: the online
network chooses the bootstrap action and the target network values it.

`train_dqn` writes to out_dir: dqn.pt ({"state_dict", "metadata"}), dqn.json (the metadata), learning_curve.csv
(episode, return, steps, epsilon, loss, ...), learning_curve.png, and checkpoint.pt every 50 episodes (network,
optimiser, buffer, RNG states), so an interrupted training resumes where it stopped; the checkpoint is deleted
when training completes (keep_checkpoint=True keeps it). Each episode resets the env with a seed derived from
(seed, episode), so a resumed run is identical to an uninterrupted one.
"""
from __future__ import annotations

import csv
import json
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from avlib.files import atomic_write
from avlib.policies.models import DQN_METADATA_FILE, DQN_MODEL_FILE
from avlib.policies.qnetwork import QNetwork
from avlib.study.store import code_commit
from avlib.study.tasks import derive_seed

CURVE_FILE = "learning_curve.csv"
PLOT_FILE = "learning_curve.png"
CHECKPOINT_FILE = "checkpoint.pt"
CURVE_FIELDS = ("episode", "return", "steps", "epsilon", "loss", "success", "object", "wall_s")


@dataclass
class DQNSettings:
    """Hyper-parameters; the defaults are the paper's (docs/method.md M4.9)."""

    hidden: tuple[int, ...] = (128, 128, 128, 128)
    lr: float = 0.005
    adam_eps: float = 1e-7  # Keras default
    gamma: float = 0.9
    epsilon_start: float = 1.0
    epsilon_decay: float = 0.996
    epsilon_min: float = 0.01
    buffer_size: int = 200_000
    batch_size: int = 64
    min_buffer: int = 64  # learning (and epsilon decay) starts once the buffer holds this many transitions
    fit_batch: int = 32  # Keras fit's default mini-batch: 64 samples -> 2 gradient steps per learning step
    loss: str = "mse"  # "mse" (paper) or "huber"
    target_sync: int = 0  # 0: bootstrap from the same network (paper); K > 0: target network synced every K steps
    double: bool = False  # double DQN: the online network picks a', the target network (if any) values it
    init: str = "glorot"  # "glorot" (Keras default) or "torch" (PyTorch's default Linear init)

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.loss not in ("mse", "huber"):
            raise ValueError(f"loss must be 'mse' or 'huber', got {self.loss!r}")
        if self.init not in ("glorot", "torch"):
            raise ValueError(f"init must be 'glorot' or 'torch', got {self.init!r}")
        if self.double and self.target_sync <= 0:
            raise ValueError("double DQN needs a target network: set target_sync > 0 (e.g. 100 learning steps)")
        if not (0 < self.fit_batch <= self.batch_size):
            raise ValueError(f"fit_batch must be in 1..batch_size ({self.batch_size}), got {self.fit_batch}")



class ReplayBuffer:
    """Ring buffer of (s, a, r, s', done) in numpy arrays; uniform sampling with replacement."""

    def __init__(self, capacity: int, obs_dim: int):
        self.capacity, self.obs_dim = int(capacity), int(obs_dim)
        self.s = np.zeros((self.capacity, obs_dim), np.float32)
        self.s2 = np.zeros((self.capacity, obs_dim), np.float32)
        self.a = np.zeros(self.capacity, np.int64)
        self.r = np.zeros(self.capacity, np.float32)
        self.done = np.zeros(self.capacity, np.float32)
        self.n = 0  # transitions ever stored

    def __len__(self) -> int:
        return min(self.n, self.capacity)

    def add(self, s, a: int, r: float, s2, done: bool) -> None:
        i = self.n % self.capacity
        self.s[i], self.a[i], self.r[i], self.s2[i], self.done[i] = s, a, r, s2, float(done)
        self.n += 1

    def sample(self, rng: np.random.Generator, k: int):
        idx = rng.integers(0, len(self), size=k)
        return self.s[idx], self.a[idx], self.r[idx], self.s2[idx], self.done[idx]

    def state_dict(self) -> dict:
        m = len(self)
        return {"capacity": self.capacity, "obs_dim": self.obs_dim, "n": self.n, "s": self.s[:m].copy(),
                "a": self.a[:m].copy(), "r": self.r[:m].copy(), "s2": self.s2[:m].copy(),
                "done": self.done[:m].copy()}

    def load_state_dict(self, d: dict) -> None:
        m = len(d["a"])
        self.n = int(d["n"])
        for k in ("s", "a", "r", "s2", "done"):
            getattr(self, k)[:m] = np.asarray(d[k])


class DQNAgent:
    """Epsilon-greedy deep Q-learning agent (the paper's algorithm by default; see the module docstring)."""

    def __init__(self, obs_dim: int, n_actions: int, settings: DQNSettings | None = None, seed: int = 0):
        self.settings = s = settings or DQNSettings()
        self.obs_dim, self.n_actions = int(obs_dim), int(n_actions)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.q = QNetwork(obs_dim, n_actions, s.hidden, s.init)
        self.target = None
        if s.target_sync > 0:
            self.target = QNetwork(obs_dim, n_actions, s.hidden, s.init)
            self.target.load_state_dict(self.q.state_dict())
            self.target.requires_grad_(False)
        self.opt = torch.optim.Adam(self.q.parameters(), lr=s.lr, eps=s.adam_eps)
        self.buffer = ReplayBuffer(s.buffer_size, obs_dim)
        self.epsilon = float(s.epsilon_start)
        self.learn_steps = 0

    # ---- acting -------------------------------------------------------------------------------------------
    def q_values(self, obs) -> np.ndarray:
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs, np.float32)).reshape(-1, self.obs_dim)
            return self.q(x).numpy()

    def act(self, obs, epsilon: float | None = None) -> int:
        """Random action iff rand < epsilon (default: the current training epsilon), else the argmax."""
        eps = self.epsilon if epsilon is None else float(epsilon)
        if self.rng.random() < eps:
            return int(self.rng.integers(self.n_actions))
        return int(np.argmax(self.q_values(obs)[0]))

    def remember(self, s, a: int, r: float, s2, terminated: bool) -> None:
        self.buffer.add(s, a, r, s2, terminated)

    # ---- learning -----------------------------------------------------------------------------------------
    def learn(self) -> float | None:
        """One learning step (sample a batch, fit); returns the mean loss, or None while the buffer is short."""
        st = self.settings
        if len(self.buffer) < st.min_buffer:
            return None
        s, a, r, s2, done = (torch.as_tensor(x) for x in self.buffer.sample(self.rng, st.batch_size))
        with torch.no_grad():  # targets once, before fitting (Keras predict, then fit)
            q2 = (self.target or self.q)(s2)
            if st.double and self.target is not None:  # van Hasselt et al. 2016: select online, evaluate target
                boot = q2.gather(1, self.q(s2).argmax(1, keepdim=True))[:, 0]
            else:
                boot = q2.max(1).values
            y = r + st.gamma * boot * (1.0 - done)
        perm = torch.as_tensor(self.rng.permutation(st.batch_size))
        losses = []
        for k in range(0, st.batch_size, st.fit_batch):
            idx = perm[k:k + st.fit_batch]
            q_sa = self.q(s[idx]).gather(1, a[idx, None])[:, 0]
            if st.loss == "mse":  # MSE over all outputs; the untaken actions have zero error
                loss = ((q_sa - y[idx]) ** 2).sum() / (len(idx) * self.n_actions)
            else:
                loss = nn.functional.smooth_l1_loss(q_sa, y[idx])
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            losses.append(loss.item())
        self.learn_steps += 1
        if self.target is not None and self.learn_steps % st.target_sync == 0:
            self.target.load_state_dict(self.q.state_dict())
        self.epsilon = max(st.epsilon_min, self.epsilon * st.epsilon_decay)
        return float(np.mean(losses))

    # ---- persistence --------------------------------------------------------------------------------------
    def checkpoint(self) -> dict:
        return {"q": self.q.state_dict(), "target": None if self.target is None else self.target.state_dict(),
                "opt": self.opt.state_dict(), "buffer": self.buffer.state_dict(), "epsilon": self.epsilon,
                "learn_steps": self.learn_steps, "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state()}

    def restore(self, ck: dict) -> None:
        self.q.load_state_dict(ck["q"])
        if self.target is not None and ck.get("target") is not None:
            self.target.load_state_dict(ck["target"])
        self.opt.load_state_dict(ck["opt"])
        self.buffer.load_state_dict(ck["buffer"])
        self.epsilon = float(ck["epsilon"])
        self.learn_steps = int(ck["learn_steps"])
        self.rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])


# ---- model files ----------------------------------------------------------------------------------------------
def versions(git: str | None = None) -> dict[str, str]:
    """Versions of avlib (and its commit: `git`, else code_commit() now), Python, torch, numpy, gymnasium."""
    from avlib import __version__

    out = {"avlib": str(__version__), "git": git or code_commit(), "python": platform.python_version(),
           "torch": str(torch.__version__), "numpy": str(np.__version__)}
    try:
        import gymnasium

        out["gymnasium"] = str(gymnasium.__version__)
    except ImportError:  # pragma: no cover
        pass
    return out


def save_model(path: str | Path, q: QNetwork, metadata: dict) -> Path:
    """dqn.pt = {"state_dict", "metadata"} (loadable with torch.load(weights_only=True)); dqn.json beside it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {**metadata, "obs_dim": q.obs_dim, "n_actions": q.n_actions, "hidden": list(q.hidden)}
    meta = json.loads(json.dumps(meta, default=str))  # plain types only, so weights_only loading works
    atomic_write(path, lambda fh: torch.save({"state_dict": q.state_dict(), "metadata": meta}, fh))
    path.with_name(DQN_METADATA_FILE if path.name == DQN_MODEL_FILE else path.stem + ".json").write_text(
        json.dumps(meta, indent=2, default=str) + "\n")
    return path



# ---- training -------------------------------------------------------------------------------------------------
def training_episode_seed(seed: int, episode: int) -> int:
    """Reset seed of one training episode (independent of where a resumed run started)."""
    return derive_seed(int(seed), int(episode), bits=32)


def _write_curve(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def read_curve(path: str | Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_curve(rows: list[dict], path: str | Path, window: int = 50) -> Path:
    """Return and steps per episode with a moving average, epsilon, loss and the success rate over the last 100
    episodes, as a PNG at `path`. Uses a
    matplotlib Figure without pyplot, so it never changes the backend of a running notebook."""
    from matplotlib.figure import Figure

    ep = np.array([int(r["episode"]) for r in rows])
    ret = np.array([float(r["return"]) for r in rows])
    steps = np.array([float(r["steps"]) for r in rows])
    eps = np.array([float(r["epsilon"]) for r in rows])
    loss = np.array([float(r["loss"]) if r["loss"] not in ("", None) else np.nan for r in rows])
    success = np.array([float(r.get("success", np.nan) or 0.0) for r in rows])

    def smooth(x):
        w = max(1, min(window, len(x)))
        c = np.cumsum(np.insert(np.nan_to_num(x), 0, 0.0))
        return (c[w:] - c[:-w]) / w, ep[w - 1:]

    fig = Figure(figsize=(8, 10))
    ax = fig.subplots(4, 1, sharex=True)
    ax[0].plot(ep, ret, ".", ms=2, alpha=0.3, label="return")
    m, e = smooth(ret)
    ax[0].plot(e, m, "C1", label=f"mean of {min(window, len(ret))}")
    ax[0].set_ylabel("return")
    ax[0].legend(loc="lower right")
    w100 = max(1, min(100, len(success)))
    c = np.cumsum(np.insert(success, 0, 0.0))
    ax[3].plot(ep[w100 - 1:], (c[w100:] - c[:-w100]) / w100, "C0")
    ax[3].set_ylim(-0.02, 1.02)
    ax[3].set_ylabel(f"success, last {w100}")
    m, e = smooth(steps)
    ax[1].plot(e, m, "C2", label="moves (mean)")
    ax[1].set_ylabel("moves per episode")
    a2 = ax[1].twinx()
    a2.plot(ep, eps, "C3", lw=1)
    a2.set_ylabel("epsilon", color="C3")
    ax[2].semilogy(ep, loss, "C4", lw=0.8)
    ax[2].set_ylabel("mean loss")
    ax[3].set_xlabel("episode")
    fig.suptitle("DQN learning curve")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=80)
    return path


def train_dqn(env, episodes: int = 1300, seed: int = 0, out_dir: str | Path = Path("results/models/dqn"), *,
              settings: DQNSettings | None = None, checkpoint_every: int = 50, resume: bool = True,
              keep_checkpoint: bool = False, plot: bool = True, env_description: dict | None = None,
              log: Callable[[str], None] | None = print, log_every: int = 50) -> tuple[DQNAgent, list[dict]]:
    """Train a DQN on a gymnasium env for `episodes` episodes (resuming from out_dir/checkpoint.pt if present);
    writes the model, metadata, learning curve and plot to out_dir. Returns (agent, learning-curve rows)."""
    settings = settings or DQNSettings()
    commit = code_commit()  # the code this run starts with (the model's files are written into the tree later)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    obs_dim = int(np.prod(env.observation_space.shape))
    n_actions = int(env.action_space.n)
    agent = DQNAgent(obs_dim, n_actions, settings, seed)
    rows: list[dict] = []
    wall_before = 0.0
    ck_path = out / CHECKPOINT_FILE
    if resume and ck_path.exists():
        ck = torch.load(ck_path, map_location="cpu", weights_only=False)
        if ck["settings"] != asdict(settings) or ck["seed"] != seed or ck["obs_dim"] != obs_dim:
            raise ValueError(f"{ck_path} was written with other settings/seed; delete it or pass resume=False")
        agent.restore(ck["agent"])
        rows = ck["rows"]
        wall_before = float(ck["wall_s"])
        if log:
            log(f"resuming from {ck_path} after episode {len(rows)}")
    base = getattr(env, "unwrapped", env)
    desc = env_description or (base.description() if hasattr(base, "description")
                               else {"env": type(base).__name__})
    t_start = time.perf_counter()

    def wall() -> float:
        return wall_before + time.perf_counter() - t_start

    def save_checkpoint() -> None:
        ck = {"agent": agent.checkpoint(), "rows": rows, "wall_s": wall(), "settings": asdict(settings),
              "seed": seed, "obs_dim": obs_dim}
        atomic_write(ck_path, lambda fh: torch.save(ck, fh))

    for ep in range(len(rows), episodes):
        obs, info = env.reset(seed=training_episode_seed(seed, ep))
        total, n, losses, done = 0.0, 0, [], False
        while not done:
            a = agent.act(obs)
            obs2, r, terminated, truncated, info = env.step(a)
            agent.remember(obs, a, r, obs2, terminated)  # truncation is not terminal
            loss = agent.learn()
            if loss is not None:
                losses.append(loss)
            obs, total, n = obs2, total + float(r), n + 1
            done = terminated or truncated
        rows.append({"episode": ep + 1, "return": total, "steps": n, "epsilon": agent.epsilon,
                     "loss": float(np.mean(losses)) if losses else float("nan"),
                     "success": int(bool(info.get("grasp_found", terminated))), "object": info.get("object", ""),
                     "wall_s": wall()})
        if log and log_every and (ep + 1) % log_every == 0:
            last = rows[-log_every:]
            log(f"episode {ep + 1}/{episodes}: mean return {np.mean([r['return'] for r in last]):.2f}, "
                f"mean moves {np.mean([r['steps'] for r in last]):.2f}, epsilon {agent.epsilon:.3f}, "
                f"loss {_nanmean([r['loss'] for r in last]):.4g}, {wall():.0f} s")
        if checkpoint_every and (ep + 1) % checkpoint_every == 0 and ep + 1 < episodes:
            save_checkpoint()
            _write_curve(out / CURVE_FILE, rows)

    meta = {"algorithm": "DQN (Natarajan, Brown & Calli 2021, 4.3.2; docs/method.md M4.9)",
            "settings": asdict(settings), "seed": seed, "episodes": len(rows),
            "learning_steps": agent.learn_steps, "transitions": agent.buffer.n, "final_epsilon": agent.epsilon,
            "wall_time_s": round(wall(), 2), "env": desc, "versions": versions(commit),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "last_100": curve_summary(rows[-100:])}
    save_model(out / DQN_MODEL_FILE, agent.q, meta)
    _write_curve(out / CURVE_FILE, rows)
    if plot and rows:
        plot_curve(rows, out / PLOT_FILE)
    if keep_checkpoint:
        save_checkpoint()
    elif ck_path.exists():
        ck_path.unlink()
    return agent, rows


def _nanmean(x) -> float:
    a = np.asarray(x, float)
    return float(np.mean(a[np.isfinite(a)])) if np.isfinite(a).any() else float("nan")


def curve_summary(rows: list[dict]) -> dict:
    if not rows:
        return {}
    return {"episodes": len(rows), "mean_return": float(np.mean([r["return"] for r in rows])),
            "mean_moves": float(np.mean([r["steps"] for r in rows])),
            "success_rate": float(np.mean([r["success"] for r in rows]))}
