"""Episode engine and exact BFS on a grasp oracle that depends only on the set of views (and with the real
synthesiser where it matters)."""
import itertools
from dataclasses import dataclass

import numpy as np
import pytest

from avlib.episode.bfs import bfs_search, run_bfs_episode
from avlib.episode.engine import ViewCache, effective_steps, run_episode
from avlib.geometry import Viewpoint, chord_distance, is_valid, move, step_arc_length
from avlib.policies import BrickPolicy, RandomPolicy, make_policy
from avlib.policies.base import PolicyError
from avlib.sim.scene import Scene

START = Viewpoint(180.0, 180.0 / 7.0)


@dataclass
class FakeGrasp:
    quality: float = 170.0
    width: float = 0.05

    def to_json(self):
        return {"quality": self.quality, "width": self.width}


def oracle(state):
    """A grasp exists iff some view looks from azimuth 190-260 and polar >= 40, and another from polar >= 55."""
    vps = state.viewpoints
    a = any(190 <= v.azimuth <= 260 and v.polar >= 40 for v in vps)
    b = sum(v.polar >= 55 for v in vps) >= 1
    return FakeGrasp() if (a and b) else None


@pytest.fixture(scope="module")
def scene():
    with Scene("prism_10x8x4", yaw_deg=40.0) as s:
        yield s


@pytest.fixture(scope="module")
def cache(scene):
    return ViewCache(scene)


def brute_force(start, depth, pred):
    """Minimal k <= depth such that some sequence of k valid moves gives a view set satisfying pred."""
    for k in range(depth + 1):
        for dirs in itertools.product(range(8), repeat=k):
            path, ok = [start], True
            for d in dirs:
                nv = move(path[-1], d)
                if not is_valid(nv):
                    ok = False
                    break
                path.append(nv)
            if ok and pred(path):
                return k, path
    return None, None


def test_bfs_equals_brute_force(cache):
    def pred(path):
        class S:
            viewpoints = path
        return oracle(S) is not None

    k, _ = brute_force(START, 3, pred)
    res = bfs_search(cache, START, max_moves=3, synthesizer=oracle)
    assert k is not None and res.success and res.steps == k
    assert pred(res.path) and len(res.path) == k + 1
    # every move in the returned path is a valid 20 deg great-circle move
    for a, b in zip(res.path, res.path[1:]):
        assert any(move(a, d).key() == b.key() for d in range(8)) and is_valid(b)


def test_bfs_reports_failure_and_budget(cache):
    never = lambda state: None  # noqa: E731
    res = bfs_search(cache, START, max_moves=2, synthesizer=never)
    assert not res.success and res.steps is None and not res.budget_exhausted
    assert res.nodes_per_level[0] == 1 and res.nodes_per_level[1] == 8
    capped = bfs_search(cache, START, max_moves=3, synthesizer=never, max_evaluations=20)
    assert capped.budget_exhausted and capped.evaluations == 20


def test_bfs_never_needs_more_steps_than_a_policy(scene, cache):
    bfs = bfs_search(cache, START, synthesizer=oracle)
    assert bfs.success
    for seed in range(6):
        rec = run_episode(scene, RandomPolicy(), seed=seed, cache=cache, synthesizer=oracle)
        if rec.success:
            assert rec.steps >= bfs.steps
    rec = run_episode(scene, BrickPolicy(), cache=cache, synthesizer=oracle)
    assert (not rec.success) or rec.steps >= bfs.steps


def test_random_is_reproducible_and_moves_are_valid_arcs(scene, cache):
    never = lambda state: None  # noqa: E731
    a = run_episode(scene, RandomPolicy(), seed=7, cache=cache, synthesizer=never)
    b = run_episode(scene, RandomPolicy(), seed=7, cache=cache, synthesizer=never)
    c = run_episode(scene, RandomPolicy(), seed=8, cache=cache, synthesizer=never)
    assert [v.key() for v in a.path] == [v.key() for v in b.path]
    assert [v.key() for v in a.path] != [v.key() for v in c.path]
    assert not a.success and a.steps == 5 and len(a.path) == 6
    for x, y in zip(a.path, a.path[1:]):
        assert chord_distance(x, y) == pytest.approx(2 * 0.40 * np.sin(np.radians(10)), abs=1e-9)
        assert y.polar <= 85
    assert a.effective_steps == pytest.approx(5 * chord_distance(a.path[0], a.path[1]) / step_arc_length())
    assert len(a.timings["grasp_s"]) == 6 and len(a.timings["policy_s"]) == 5


def test_brick_goes_northeast_and_invalid_moves_fall_back(scene, cache):
    never = lambda state: None  # noqa: E731
    rec = run_episode(scene, BrickPolicy(), cache=cache, synthesizer=never)
    for x, y in zip(rec.path, rec.path[1:]):
        assert y.key() == move(x, "NE").key()

    class AlwaysSouth:
        name = "south"

        def reset(self, seed):
            pass

        def choose(self, state, path):
            return 4  # S

    rec = run_episode(scene, AlwaysSouth(), cache=cache, synthesizer=never, start=Viewpoint(180, 75), max_moves=1)
    # from (180, 75): S (polar 95), SW and SE (89.45) are invalid; the fallback order S, SW, SE, W takes W
    assert rec.path[1].key() == move(Viewpoint(180, 75), "W").key()


def test_success_at_start_means_zero_steps(scene, cache):
    always = lambda state: FakeGrasp()  # noqa: E731
    rec = run_episode(scene, RandomPolicy(), seed=1, cache=cache, synthesizer=always)
    assert rec.success and rec.steps == 0 and rec.path == [START]
    bfs = run_bfs_episode(scene, synthesizer=always)
    assert bfs.success and bfs.steps == 0
    js = rec.to_json()
    assert js["grasp"] == {"quality": 170.0, "width": 0.05} and js["path"] == [[180.0, 180.0 / 7.0]]


def test_effective_steps_formula():
    path = [START, move(START, "N"), Viewpoint(0, 45)]
    d = chord_distance(path[0], path[1]) + chord_distance(path[1], path[2])
    assert effective_steps(path) == pytest.approx(d / (0.40 * np.radians(20)))


def test_unknown_policy_is_a_clear_error():
    with pytest.raises(PolicyError, match="policies: random, brick"):
        make_policy("telepathy")


@pytest.mark.slow
@pytest.mark.parametrize("obj,yaw", [("prism_10x8x4", 0.0), ("prism_20x6x5", 100.0), ("door_handle", 45.0),
                                     ("lego_l_assembly", 200.0)])
def test_bfs_needs_no_more_steps_than_any_policy_real_grasps(obj, yaw):
    """With the real synthesiser: on every pose tried, BFS's step count is <= every policy's."""
    with Scene(obj, yaw_deg=yaw) as scene:
        cache = ViewCache(scene)
        bfs = run_bfs_episode(scene, cache=cache)
        assert not bfs.extra["bfs_budget_exhausted"]
        for name in ("random", "brick", "heuristic2d", "heuristic3d", "infogain"):
            rec = run_episode(scene, make_policy(name), seed=3, cache=cache)
            if name == "infogain":  # it jumps between 34 fixed viewpoints: not a compass-move path
                continue
            if rec.success:
                assert bfs.success and bfs.steps <= rec.steps, (name, rec.steps, bfs.steps)
            else:  # every step-wise move is a 20 deg great-circle arc, polar <= 85
                for a, b in zip(rec.path, rec.path[1:]):
                    assert any(move(a, d).key() == b.key() for d in range(8)) and b.polar <= 85
