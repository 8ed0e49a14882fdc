"""A gymnasium environment of the active-vision task (the Q-learning environment of docs/method.md M4.9).

`ActiveVisionEnv` (registered by `import avlib` as "avlib/ActiveVision-v0"):

- observation: Box(52,) float32, the HAF state vector (avlib.policies.haf, grid n = 5) of the current fused state
  seen from the current viewpoint: 25 object heights, 25 unexplored heights (cm above the object's lowest point),
  then azimuth and polar angle in radians (see `haf_observation`);
- action: Discrete(8), compass directions 0..7 = N, NE, E, SE, S, SW, W, NW; an invalid move goes through the
  fallback order d, d+1, d-1, ... (avlib.geometry.move_with_fallback), so every action moves the camera;
- reward: +5 when a grasp is found after the move, else -1;
- terminated when a grasp is found; truncated after 5 moves (avlib.config.MAX_MOVES) without a grasp;
- reset(seed, options): an object uniformly from `objects` (default the six training objects), one of its stable
  poses uniformly, an integer yaw uniformly in that pose's [yaw_min, yaw_max] (inclusive), a settled Scene (the
  previous one is closed), and the start view. options may override "object", "pose_index", "yaw_deg", "start".

Differences from the original environment (say so when comparing):
- start viewpoint: the original's Q-learning environment starts at (180, 45) deg, our benchmark (docs/method.md M1.2) and
  `avlib.episode.run_episode` start every policy at (180, 180/7) deg. The default here is the benchmark start
  (config.viewsphere.start) so that the policy is trained where it is tested; pass `start=(180, 45)` for the
  original's setting.
- start states that already have a grasp: the original kept them (the agent then acted on a solved state). Here
  reset resamples object/pose/yaw up to `max_resample` times so that every episode needs at least one move; if
  all draws are solved at the start, the last one is kept and info["start_has_grasp"] is True. Scenes that fail
  to settle (avlib.sim.SettleError) or whose start frame is unusable (avlib.perception.PerceptionError) are
  resampled the same way. A later frame that perception cannot use (e.g. no table plane visible) adds no view:
  the move still counts (reward -1; the state is unchanged, only the angles move) and info["view_error"] says
  why. (The original had no such case; avlib.episode.run_episode raises instead.)
- at most 5 moves (the original's loop allowed a 6th); the step limit is a truncation, not a terminal state.

info: {"object", "yaw_deg", "pose_index", "grasp_found", "path" ([[azimuth, polar] deg, ...] start first), "steps",
"start_has_grasp", "resamples"}; after a step also "direction_taken" (after the fallback).

Tests inject `make_scene(object_id, yaw_deg, pose_index, config) -> scene`, `make_cache(scene, config) -> cache`
(with start_state(vp) / add(state, vp), like avlib.episode.ViewCache) and `synthesizer(state) -> grasp or None`,
so gymnasium's env_checker can run on a fast fake.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from avlib.config import MAX_MOVES, AvConfig, paper
from avlib.geometry import Viewpoint, move_with_fallback
from avlib.perception.cloud import PerceptionError
from avlib.policies.haf import N_ACTIONS, OBS_DIM, haf_observation, observation_bounds
from avlib.sim.objects import (
    PROCEDURAL_POSES,
    TRAIN_OBJECTS,
    YCB_OBJECTS,
    ObjectSpec,
    StablePose,
)

if TYPE_CHECKING:
    from avlib.episode.engine import ViewCache
    from avlib.episode.memo import Synthesizer
    from avlib.grasp.synthesis import GraspConfig
    from avlib.sim.scene import Scene

REWARD_GRASP = 5.0
REWARD_MOVE = -1.0


def observation_space() -> spaces.Box:
    """Box(52,) float32: heights in [0, 100] cm, azimuth in [0, 2 pi], polar in [0, pi]."""
    low, high = observation_bounds()
    return spaces.Box(low, high, shape=(OBS_DIM,), dtype=np.float32)


def object_poses(obj: str | ObjectSpec) -> tuple[StablePose, ...]:
    """Stable poses of an object id without building its mesh (falls back to avlib.sim.objects.get_object)."""
    if isinstance(obj, ObjectSpec):
        return obj.poses
    if obj in PROCEDURAL_POSES:
        return PROCEDURAL_POSES[obj][0]
    if obj in YCB_OBJECTS:
        return YCB_OBJECTS[obj][0]
    from avlib.sim.objects import get_object

    return get_object(obj).poses


def _default_make_scene(obj: str | ObjectSpec, yaw_deg: float, pose_index: int, config: AvConfig) -> Scene:
    from avlib.sim.scene import Scene

    return Scene(obj, yaw_deg=yaw_deg, pose_index=pose_index, config=config)


def _default_make_cache(scene: Scene, config: AvConfig) -> ViewCache:
    from avlib.episode.engine import ViewCache

    return ViewCache(scene, config)


class ActiveVisionEnv(gym.Env):
    """The active-vision grasping task as a gymnasium environment (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, objects: Sequence[str | ObjectSpec] | None = None, config: AvConfig | None = None, *,
                 start: tuple[float, float] | Viewpoint | None = None, max_moves: int = MAX_MOVES,
                 max_resample: int = 20, synthesizer: Synthesizer | None = None,
                 make_scene: Callable[..., Any] | None = None, make_cache: Callable[..., Any] | None = None,
                 grasp_config: GraspConfig | None = None):
        super().__init__()
        self.config = config or paper()
        self.objects = list(objects) if objects is not None else list(TRAIN_OBJECTS)
        if not self.objects:
            raise ValueError("ActiveVisionEnv needs at least one object")
        self._poses = [object_poses(o) for o in self.objects]
        self.start = self._viewpoint(start) if start is not None else Viewpoint(*self.config.viewsphere.start)
        self.max_moves = int(max_moves)
        self.max_resample = int(max_resample)
        if synthesizer is None:
            from avlib.episode.engine import default_synthesizer

            synthesizer = default_synthesizer(grasp_config)
        self.synthesizer = synthesizer
        self.make_scene = make_scene or _default_make_scene
        self.make_cache = make_cache or _default_make_cache
        self.observation_space = observation_space()
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.scene = None
        self.cache = None
        self.state = None
        self.path: list[Viewpoint] = []
        self.steps = 0
        self.grasp = None
        self._episode: dict[str, Any] = {}
        self._done = True

    @staticmethod
    def _viewpoint(v) -> Viewpoint:
        return v if isinstance(v, Viewpoint) else Viewpoint(float(v[0]), float(v[1]))

    # ---- episode ------------------------------------------------------------------------------------------
    def _close_scene(self) -> None:
        if self.scene is not None and hasattr(self.scene, "close"):
            self.scene.close()
        self.scene, self.cache, self.state = None, None, None

    def _draw(self, options: dict) -> tuple[Any, str, int, float]:
        rng = self.np_random
        if "object" in options:
            obj = options["object"]
            poses = object_poses(obj)
        else:
            i = int(rng.integers(len(self.objects)))
            obj, poses = self.objects[i], self._poses[i]
        pi = int(options["pose_index"]) if "pose_index" in options else int(rng.integers(len(poses)))
        if "yaw_deg" in options:
            yaw = float(options["yaw_deg"])
        else:
            p = poses[pi]
            yaw = float(rng.integers(math.ceil(p.yaw_min), math.floor(p.yaw_max) + 1))
        oid = obj.id if isinstance(obj, ObjectSpec) else str(obj)
        return obj, oid, pi, yaw

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        start = self._viewpoint(options["start"]) if "start" in options else self.start
        fixed = any(k in options for k in ("object", "pose_index", "yaw_deg"))
        attempts = 1 if fixed else max(1, self.max_resample + 1)
        from avlib.sim.scene import SettleError

        last_error: Exception | None = None
        built = False
        for attempt in range(attempts):
            obj, oid, pi, yaw = self._draw(options)
            try:
                scene = self.make_scene(obj, yaw, pi, self.config)
            except (SettleError, PerceptionError) as exc:  # resample an unstable placement
                last_error = exc
                if fixed:
                    raise
                continue
            cache = self.make_cache(scene, self.config)
            try:
                state = cache.start_state(start)
            except PerceptionError as exc:  # an unusable start frame: resample
                last_error = exc
                if hasattr(scene, "close"):
                    scene.close()
                if fixed:
                    raise
                continue
            self._close_scene()  # the previous scene (or the solved draw before this one)
            built = True
            self.scene, self.cache, self.state = scene, cache, state
            self.grasp = self.synthesizer(self.state)
            self._episode = {"object": oid, "yaw_deg": float(yaw), "pose_index": int(pi),
                             "start_has_grasp": self.grasp is not None, "resamples": attempt}
            if self.grasp is None:
                break
        if not built:
            raise RuntimeError(f"ActiveVisionEnv.reset: no scene could be built in {attempts} draws "
                               f"(last error: {last_error})")
        self.path = [start]
        self.steps = 0
        self._done = False
        return haf_observation(self.state, start), self._info()

    def _info(self) -> dict[str, Any]:
        return {**self._episode, "grasp_found": self.grasp is not None,
                "path": [[float(v.azimuth), float(v.polar)] for v in self.path], "steps": int(self.steps)}

    def step(self, action):
        if self._done or self.state is None:
            raise RuntimeError("ActiveVisionEnv.step called on a finished episode: call reset() first")
        a = int(action)
        if not self.action_space.contains(a):
            raise ValueError(f"action {action!r} is outside Discrete(8) (0..7 = N, NE, E, SE, S, SW, W, NW)")
        nxt, taken = move_with_fallback(self.path[-1], a, self.config.viewsphere)
        view_error = None
        try:
            self.state = self.cache.add(self.state, nxt)
        except PerceptionError as exc:  # an unusable frame (e.g. no table visible): the move adds no view
            view_error = str(exc)
        self.path.append(nxt)
        self.steps += 1
        self.grasp = self.synthesizer(self.state)
        terminated = self.grasp is not None
        truncated = (not terminated) and self.steps >= self.max_moves
        reward = REWARD_GRASP if terminated else REWARD_MOVE
        self._done = terminated or truncated
        info = self._info()
        info["direction_taken"] = int(taken)
        if view_error is not None:
            info["view_error"] = view_error
        return haf_observation(self.state, nxt), float(reward), bool(terminated), bool(truncated), info

    def render(self):
        return None

    def description(self) -> dict[str, Any]:
        """What a trained model records about its environment: the gymnasium id, the object ids, the start
        viewpoint (azimuth, polar in deg) and the move limit."""
        return {"env": "avlib/ActiveVision-v0", "objects": [getattr(o, "id", o) for o in self.objects],
                "start": [self.start.azimuth, self.start.polar], "max_moves": self.max_moves}

    def close(self):
        self._close_scene()
        self._done = True
        super().close()
