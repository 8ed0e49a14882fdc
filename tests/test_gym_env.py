"""avlib.learning.gym_env.ActiveVisionEnv: gymnasium API (env_checker) on a fast fake scene, and the task semantics
(observation, rewards, termination, truncation after 5 moves, fallback, resampling of solved starts)."""
from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import avlib  # registers avlib/ActiveVision-v0
from avlib.learning.gym_env import ActiveVisionEnv
from avlib.policies.haf import OBS_DIM, haf_observation
from avlib.sim.objects import TRAIN_OBJECTS, ObjectSpec, StablePose


class FakeScene:
    def __init__(self, obj, yaw_deg, pose_index, config):
        self.obj, self.yaw_deg, self.pose_index, self.closed = obj, yaw_deg, pose_index, False
        FakeScene.built.append(self)

    def close(self):
        self.closed = True


FakeScene.built = []


class FakeState:
    def __init__(self, scene, views):
        self.scene, self.views = scene, tuple(views)
        rng = np.random.default_rng(int(scene.yaw_deg))
        w = 0.03 + 0.0005 * scene.yaw_deg
        self.object_points = np.c_[0.45 + rng.uniform(-w, w, (200, 2)), rng.uniform(0.125, 0.18, 200)]
        n = max(50, 400 - 60 * len(self.views))
        self.unexplored_points = np.c_[0.45 + rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(0.125, 0.2, n)]


class FakeCache:
    def __init__(self, scene, config):
        self.scene = scene

    def start_state(self, vp):
        return FakeState(self.scene, [vp])

    def add(self, state, vp):
        return FakeState(self.scene, state.views + (vp,))


def polar_grasp(state):
    """A grasp once some view has a polar angle above 60 deg (two S moves from the benchmark start)."""
    return "grasp" if max(v.polar for v in state.views) > 60.0 else None


def fake_env(**kw):
    kw.setdefault("synthesizer", polar_grasp)
    return ActiveVisionEnv(make_scene=FakeScene, make_cache=FakeCache, **kw)


def test_env_checker_passes_on_fake():
    import warnings

    env = fake_env()
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    env.close()
    assert not [str(w.message) for w in rec], [str(w.message) for w in rec]


def test_spaces_and_observation():
    env = fake_env()
    assert env.observation_space.shape == (52,) == (OBS_DIM,) and env.observation_space.dtype == np.float32
    assert env.action_space == gym.spaces.Discrete(8)
    obs, info = env.reset(seed=1)
    assert obs.shape == (52,) and obs.dtype == np.float32 and obs in env.observation_space
    assert obs[-2] == pytest.approx(math.pi) and obs[-1] == pytest.approx(math.radians(180 / 7))
    assert set(info) >= {"object", "yaw_deg", "pose_index", "grasp_found", "path"}
    assert info["path"] == [[180.0, 180 / 7]] and info["grasp_found"] is False
    assert info["object"] in TRAIN_OBJECTS


def test_grasp_after_two_south_moves_gives_plus_5_and_terminates():
    env = fake_env()
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(4)
    assert (r, term, trunc) == (-1.0, False, False) and info["path"][-1] == pytest.approx([180.0, 180 / 7 + 20])
    obs, r, term, trunc, info = env.step(4)
    assert (r, term, trunc) == (5.0, True, False) and info["grasp_found"] and info["steps"] == 2
    assert obs[-1] == pytest.approx(math.radians(180 / 7 + 40), abs=1e-6)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_truncated_after_five_moves_with_fallback():
    env = fake_env(synthesizer=lambda s: None)
    env.reset(seed=0)
    out = [env.step(4) for _ in range(5)]
    assert [o[1] for o in out] == [-1.0] * 5
    assert [o[2] for o in out] == [False] * 5
    assert [o[3] for o in out] == [False] * 4 + [True]
    info = out[-1][4]
    assert len(info["path"]) == 6 and info["steps"] == 5 and not info["grasp_found"]
    # the third S move from (180, 65.7) would leave the valid viewsphere (polar 85.7): the fallback takes SW
    assert [o[4]["direction_taken"] for o in out][:3] == [4, 4, 5]
    assert all(p[1] <= 85.0 + 1e-9 for p in info["path"])
    with pytest.raises(ValueError, match="Discrete"):
        env.reset(seed=0)
        env.step(8)


def test_reset_draws_objects_poses_and_integer_yaws_uniformly_and_closes_scenes():
    FakeScene.built.clear()
    env = fake_env()
    seen = {}
    for s in range(300):
        _, info = env.reset(seed=s)
        seen.setdefault(info["object"], set()).add(info["pose_index"])
        y = info["yaw_deg"]
        assert y == int(y) and 0 <= y <= 359
    assert set(seen) == set(TRAIN_OBJECTS)
    assert seen["prism_20x6x5"] == {0, 1, 2} and seen["prism_10x8x4"] == {0, 1}
    assert all(s.closed for s in FakeScene.built[:-1]) and not FakeScene.built[-1].closed
    env.close()
    assert FakeScene.built[-1].closed
    env.close()  # idempotent
    a, b = fake_env().reset(seed=7), fake_env().reset(seed=7)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_start_option_and_explicit_draw():
    env = fake_env()
    _, info = env.reset(seed=0, options={"start": (180.0, 45.0)})
    assert info["path"] == [[180.0, 45.0]]
    _, info = env.reset(seed=0, options={"object": "gasket", "pose_index": 0, "yaw_deg": 33})
    assert (info["object"], info["pose_index"], info["yaw_deg"]) == ("gasket", 0, 33.0)
    env2 = fake_env(start=(180.0, 45.0))
    assert env2.reset(seed=0)[1]["path"] == [[180.0, 45.0]]


def test_solved_starts_are_resampled():
    spec = ObjectSpec("fake_box", "procedural", Path("fake.obj"), (StablePose(0.0, 0, 0, 0, 99),), 1.0)

    def grasp_if_small_yaw(state):  # the start view already has a grasp for yaw < 80
        return "g" if state.scene.yaw_deg < 80 else None

    env = fake_env(objects=[spec], synthesizer=grasp_if_small_yaw)
    for s in range(20):
        _, info = env.reset(seed=s)
        assert info["yaw_deg"] >= 80 and not info["start_has_grasp"] and not info["grasp_found"]
    assert any(env.reset(seed=s)[1]["resamples"] > 0 for s in range(20))
    env = fake_env(objects=[spec], synthesizer=lambda s: "g", max_resample=3)
    _, info = env.reset(seed=0)  # every draw is solved: the last one is kept, and flagged
    assert info["start_has_grasp"] and info["resamples"] == 3


def test_unusable_frames_add_no_view_and_unusable_starts_are_resampled():
    from avlib.perception.cloud import PerceptionError

    class BadSouthCache(FakeCache):
        def start_state(self, vp):
            if self.scene.yaw_deg < 10:
                raise PerceptionError("no table plane found (fake)")
            return super().start_state(vp)

        def add(self, state, vp):
            if vp.polar > 40:
                raise PerceptionError("no table plane found (fake)")
            return super().add(state, vp)

    env = ActiveVisionEnv(make_scene=FakeScene, make_cache=BadSouthCache, synthesizer=polar_grasp)
    for s in range(30):
        _, info = env.reset(seed=s)
        assert info["yaw_deg"] >= 10
    obs, r, term, trunc, info = env.step(4)  # to polar 45.7: the frame is unusable
    assert (r, term, trunc) == (-1.0, False, False) and "no table plane" in info["view_error"]
    assert len(info["path"]) == 2 and obs[-1] == pytest.approx(math.radians(180 / 7 + 20), abs=1e-6)
    assert len(env.state.views) == 1  # the state did not change


def test_registered_and_made_through_gymnasium():
    assert "avlib/ActiveVision-v0" in gym.registry
    env = gym.make("avlib/ActiveVision-v0", make_scene=FakeScene, make_cache=FakeCache, synthesizer=polar_grasp)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (52,)
    env.close()
    import importlib
    import warnings

    spec = gym.registry["avlib/ActiveVision-v0"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when an id is registered over
        importlib.reload(avlib)  # registering again is skipped, not an error
    assert gym.registry["avlib/ActiveVision-v0"] is spec


def test_haf_observation_handles_an_empty_object_cloud():
    class Empty:
        object_points = np.zeros((0, 3))
        unexplored_points = np.zeros((5, 3))

    from avlib.geometry import Viewpoint

    v = haf_observation(Empty(), Viewpoint(-20.0, 30.0))
    assert v.shape == (52,) and not v[:50].any() and v[-2] == pytest.approx(math.radians(340))


@pytest.mark.slow
def test_real_scene_episode():
    """One real reset + step on a procedural training object (pybullet + open3d + grasp synthesis)."""
    env = ActiveVisionEnv(["prism_6x6x6"])
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space and obs[:25].max() > 0  # the object height map is not empty
    obs2, r, term, _, info = env.step(4)
    assert obs2 in env.observation_space and r in (-1.0, 5.0) and term == info["grasp_found"]
    from avlib.geometry import Viewpoint
    from avlib.policies.haf import state_vector

    expect = state_vector(env.state, Viewpoint(*info["path"][-1])).astype(np.float32)
    assert np.array_equal(obs2, expect)  # the observation is the HAF vector of the fused state
    env.close()
    assert env.scene is None


def test_description_names_the_objects_start_and_move_limit():
    env = ActiveVisionEnv(["prism_6x6x6", "prism_10x8x4"], start=(90.0, 40.0), max_moves=3)
    assert env.description() == {"env": "avlib/ActiveVision-v0", "objects": ["prism_6x6x6", "prism_10x8x4"],
                                 "start": [90.0, 40.0], "max_moves": 3}
    assert gym.spec(env.description()["env"]) is not None
    env.close()
