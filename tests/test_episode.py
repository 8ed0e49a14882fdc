"""Episode engine and exact BFS on a grasp oracle that depends only on the set of views (and with the real
synthesiser where it matters)."""
import itertools

import numpy as np
import pytest
from _oracles import FakeGrasp, FarViewOracle, ViewSetCache, angle_deg, seen_from_three_sides

from avlib.config import MAX_MOVES
from avlib.episode.bfs import bfs_search, run_bfs_episode
from avlib.episode.engine import ViewCache, effective_steps, run_episode
from avlib.geometry import Viewpoint, chord_distance, is_valid, move, step_arc_length
from avlib.policies import BrickPolicy, RandomPolicy, make_policy
from avlib.policies.base import PolicyError
from avlib.sim.scene import Scene

START = Viewpoint(180.0, 180.0 / 7.0)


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


def some_path_within(start, depth, pred):
    """A path of <= depth valid moves whose view set satisfies pred (depth-first over every move sequence), or
    None."""
    def walk(path):
        if pred(path):
            return path
        if len(path) > depth:
            return None
        for d in range(8):
            nv = move(path[-1], d)
            if is_valid(nv) and (found := walk(path + [nv])) is not None:
                return found
        return None

    return walk([start])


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
    assert res.nodes_per_level[:2] == [1, 8] and len(res.nodes_per_level) == 2 + 1  # levels 0..2 searched
    capped = bfs_search(cache, START, max_moves=3, synthesizer=never, max_evaluations=20)
    assert capped.budget_exhausted and capped.evaluations == 20


def assert_valid_move_path(path):
    """Every step of `path` is one of the 8 compass moves (a 20 deg great-circle arc) to a valid viewpoint."""
    for a, b in zip(path, path[1:]):
        assert any(move(a, d).key() == b.key() for d in range(8)) and is_valid(b)


def test_bfs_on_an_oracle_solvable_only_with_exactly_5_moves():
    """A grasp needs a view more than 85 deg from the start: 4 moves reach at most 80 deg, so BFS must search all
    5 levels (the whole episode budget) and return 5 moves."""
    orc = FarViewOracle(START, 85.0)
    # the oracle's minimum, independently of BFS: no sequence of <= 4 moves satisfies it
    assert some_path_within(START, 4, orc.satisfied_by) is None
    res = bfs_search(ViewSetCache(), START, synthesizer=orc, order="directions")
    assert MAX_MOVES == 5 and res.success and res.steps == 5 and not res.budget_exhausted
    assert len(res.nodes_per_level) == 5 + 1  # levels 0..5 explored
    assert len(res.path) == 6 and res.path[0] == START and orc.satisfied_by(res.path[-1:])
    assert not orc.satisfied_by(res.path[:-1])  # only the 5th move gets there
    assert_valid_move_path(res.path)
    assert angle_deg(START, res.path[-1]) <= 100.0 + 1e-9


def test_bfs_on_an_unsolvable_oracle_explores_all_5_levels():
    """A view more than 105 deg from the start is out of reach of 5 moves (at most 100 deg): BFS reports failure
    after exploring every level up to MAX_MOVES = 5, with view sets of 6 distinct viewpoints. The start is on
    the lowest valid ring (polar 85), where only N, NE and NW are valid, which keeps the exhaustive search small;
    the search is exact, so no evaluation budget."""
    start = Viewpoint(180.0, 85.0)
    orc = FarViewOracle(start, 105.0)
    res = bfs_search(ViewSetCache(), start, synthesizer=orc, max_evaluations=None, order="directions")
    assert not res.success and res.steps is None and res.grasp is None and not res.budget_exhausted
    assert len(res.nodes_per_level) == MAX_MOVES + 1 == 6  # levels 0..5
    assert res.nodes_per_level[:2] == [1, 3]  # S, SE, SW, E, W all go below polar 85
    assert all(n > 0 for n in res.nodes_per_level)  # the search did not run dry before level 5
    assert orc.largest_view_set == 6 and res.evaluations == orc.calls  # 5-move view sets were evaluated


def test_bfs_never_needs_more_steps_than_a_policy(scene, cache):
    """Episodes chosen so that each policy succeeds under the oracle (the object seen from three sides): every
    one of them is compared with BFS, whose optimum is never beaten."""
    bfs = bfs_search(cache, START, synthesizer=seen_from_three_sides)
    assert bfs.success and bfs.steps >= 1
    cases = [(RandomPolicy(), 3), (RandomPolicy(), 4), (RandomPolicy(), 7), (BrickPolicy(), 0),
             (make_policy("heuristic2d"), 0), (make_policy("heuristic3d"), 0)]
    compared = 0
    for policy, seed in cases:
        rec = run_episode(scene, policy, seed=seed, cache=cache, synthesizer=seen_from_three_sides)
        assert rec.success, f"{policy.name} seed {seed} no longer succeeds here: pick a case that does"
        assert rec.steps >= bfs.steps, (policy.name, seed, rec.steps, bfs.steps)
        compared += 1
    assert compared == len(cases)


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


COMPASS_POLICIES = ("random", "brick", "heuristic2d", "heuristic3d")


@pytest.mark.slow
@pytest.mark.parametrize("obj,yaw", [("prism_10x8x4", 0.0), ("prism_20x6x5", 100.0), ("lego_2x4_stack", 45.0),
                                     ("lego_l_assembly", 200.0)])
def test_bfs_needs_no_more_steps_than_any_policy_real_grasps(obj, yaw):
    """With the real synthesiser, on poses where every compass-move policy finds a grasp (seed 3): BFS's step
    count is <= each one's. (infogain jumps between 34 fixed viewpoints, not compass moves, so BFS does not
    bound it; on door_handle at yaw 45 no policy succeeds, so it compared nothing.)"""
    with Scene(obj, yaw_deg=yaw) as scene:
        cache = ViewCache(scene)
        bfs = run_bfs_episode(scene, cache=cache)
        assert bfs.success and not bfs.extra["bfs_budget_exhausted"]
        assert_valid_move_path(bfs.path)
        compared = []
        for name in COMPASS_POLICIES:
            rec = run_episode(scene, make_policy(name), seed=3, cache=cache)
            assert rec.success, f"{name} finds no grasp on {obj} at yaw {yaw}: pick a pose where it does"
            assert_valid_move_path(rec.path)
            assert bfs.steps <= rec.steps, (name, rec.steps, bfs.steps)
            compared.append(name)
        assert compared == list(COMPASS_POLICIES)


def test_a_view_cache_without_depth_images_builds_the_same_states():
    """keep_depth=False drops each depth image once its mask exists; states, also after changing the start view
    (which needs the masks again, so the depth is rendered again), equal those of a cache that keeps them."""
    from avlib.episode.engine import save_episode_rrd

    start = Viewpoint(180.0, 180.0 / 7.0)
    other = move(start, "N")
    with Scene("prism_10x8x4", yaw_deg=30.0) as scene:
        keep, drop = ViewCache(scene), ViewCache(scene, keep_depth=False)
        for s0 in (start, other, start):
            states = []
            for cache in (keep, drop):
                st = cache.start_state(s0)
                for d in ("E", "NE", "S"):
                    st = cache.add(st, move(s0, d))
                states.append(st)
            a, b = states
            assert np.array_equal(a.unexplored_points, b.unexplored_points)
            assert np.array_equal(a.object_points, b.object_points) and len(b.unexplored_points) > 0
        assert all(v.depth is not None for v in keep.views.values())
        assert all(v.depth is None for v in drop.views.values()) and len(drop.views) == len(keep.views)
        rec = run_episode(scene, make_policy("brick"), cache=ViewCache(scene, keep_depth=False))
        with pytest.raises(ValueError, match="keep_depth=True"):
            save_episode_rrd(rec, "/nonexistent/never_written.rrd")


def test_grasp_memo_runs_the_synthesizer_once_per_view_set():
    """The memo's answer for a view set is the synthesizer's; a known set neither builds its state nor
    synthesises again."""
    from avlib.episode.memo import GraspMemo

    calls, builds = [], []
    memo = GraspMemo(lambda state: calls.append(state) or (None if state == "empty" else f"grasp on {state}"))

    def build(name):
        return lambda: builds.append(name) or name

    a, b = frozenset({(180.0, 25.0)}), frozenset({(180.0, 25.0), (200.0, 30.0)})
    assert memo.grasp(a, build("empty")) is None and memo.grasp(b, "full") == "grasp on full"
    assert memo.grasp(a, build("other")) is None and memo.grasp(b, build("other")) == "grasp on full"
    assert calls == ["empty", "full"] and builds == ["empty"] and len(memo) == 2 and a in memo


def _row(rec):
    from avlib.episode.engine import record_to_row

    return {k: None if isinstance(v, float) and np.isnan(v) else v for k, v in record_to_row(rec).items()
            if not k.endswith("_s")}


@pytest.mark.slow
def test_shared_grasps_give_the_same_records_and_bfs_counts():
    """ViewCache(share_grasps=True): episodes on one pose share their syntheses (a random episode's view sets are
    not synthesised again by the BFS after it), and every record equals the one on a fresh cache of its own,
    BFS's bfs_views / bfs_evaluations included (they count the view sets the search needed)."""
    from avlib.grasp.synthesis import synthesize

    calls = []

    def counting(state):
        calls.append(frozenset(v.key for v in state.views))
        return synthesize(state)

    with Scene("prism_10x8x4", yaw_deg=40.0) as scene:
        fresh = [run_episode(scene, RandomPolicy(), seed=5, cache=ViewCache(scene), synthesizer=counting),
                 run_bfs_episode(scene, cache=ViewCache(scene), synthesizer=counting)]
        n_fresh = len(calls)
        calls.clear()
        shared = ViewCache(scene, keep_depth=False, share_grasps=True)
        again = [run_episode(scene, RandomPolicy(), seed=5, cache=shared, synthesizer=counting),
                 run_bfs_episode(scene, cache=shared, synthesizer=counting)]
    assert [_row(r) for r in again] == [_row(r) for r in fresh]
    assert fresh[1].extra["bfs_views"] >= 1 and fresh[1].extra["bfs_evaluations"] >= 1
    assert len(calls) == len(set(calls)) < n_fresh  # each view set synthesised once, the random episode's shared


def reference_bfs(cache, start, synth, max_moves=MAX_MOVES):
    """The plain search of avlib 0.1.0 (a fresh memo per search, states rebuilt from the start state, views
    counted as the cache's size): (steps, path keys, syntheses, views)."""
    base, memo, vps = cache.start_state(start), {}, {start.key(): start}

    def grasp(keys):
        if keys not in memo:
            st = base
            for k in sorted(keys - {start.key()}):
                st = cache.add(st, vps[k])
            memo[keys] = synth(st)
        return memo[keys]

    root = frozenset({start.key()})
    if grasp(root) is not None:
        return 0, [start.key()], len(memo), len(cache.views)
    frontier, seen = [([start], root)], {(start.key(), root)}
    for level in range(1, max_moves + 1):
        nxt = []
        for path, keys in frontier:
            for d in range(8):
                nv = move(path[-1], d)
                if not is_valid(nv):
                    continue
                vps.setdefault(nv.key(), nv)
                nkeys = keys | {nv.key()}
                if (nv.key(), nkeys) in seen:
                    continue
                seen.add((nv.key(), nkeys))
                if grasp(nkeys) is not None:
                    return level, [v.key() for v in path + [nv]], len(memo), len(cache.views)
                nxt.append((path + [nv], nkeys))
        frontier = nxt
    return None, [start.key()], len(memo), len(cache.views)


@pytest.mark.parametrize("orc", [oracle, seen_from_three_sides, FarViewOracle(START, 50.0)],
                         ids=["oracle", "three_sides", "far50"])
def test_bfs_equals_the_plain_reference_search(orc):
    """bfs_search (counting what it needed, its memo from the cache when the cache has one) gives the reference
    search's steps, path, syntheses and views on view-set oracles."""
    ref = reference_bfs(ViewSetCache(), START, orc)
    res = bfs_search(ViewSetCache(), START, synthesizer=orc, order="directions")
    assert (res.steps, [v.key() for v in res.path], res.evaluations, res.views) == ref


@pytest.mark.slow
@pytest.mark.parametrize("obj,yaw", [("prism_10x8x4", 40.0), ("lego_2x4_stack", 45.0), ("prism_20x6x5", 100.0)])
def test_bfs_equals_the_plain_reference_search_real_grasps(obj, yaw):
    """The same with the real synthesiser on seeded poses, BFS run after a random episode on a shared cache."""
    from avlib.grasp.synthesis import synthesize

    with Scene(obj, yaw_deg=yaw) as scene:
        ref = reference_bfs(ViewCache(scene, keep_depth=False), START, synthesize)
        shared = ViewCache(scene, keep_depth=False, share_grasps=True)
        run_episode(scene, RandomPolicy(), seed=11, cache=shared)
        res = bfs_search(shared, START, synthesizer=synthesize, order="directions")
        fast = bfs_search(ViewCache(scene, keep_depth=False), START, synthesizer=synthesize)
        found = _view_set_grasp(ViewCache(scene, keep_depth=False), fast.path)
    assert (res.steps, [v.key() for v in res.path], res.evaluations, res.views) == ref
    # the default order (by the 3-D heuristic's prediction) changes which optimal path is returned, never steps
    assert fast.steps == ref[0]
    assert_valid_move_path(fast.path) and found is not None


def _view_set_grasp(cache, path):
    """The real synthesiser's grasp on the view set of `path` (fused from a fresh cache), or None."""
    from avlib.grasp.synthesis import synthesize

    st = cache.start_state(path[0])
    for v in {v.key(): v for v in path[1:]}.values():
        st = cache.add(st, v)
    return synthesize(st)


def test_bfs_orders_give_the_same_steps_on_a_real_scene(cache):
    """Evaluation order within a level changes the path returned, never the number of moves: on an oracle over a
    real cache both orders give the brute-force optimum with a path that satisfies the oracle."""
    res = {o: bfs_search(cache, START, max_moves=3, synthesizer=oracle, order=o) for o in ("visibility", "directions")}
    assert res["visibility"].steps == res["directions"].steps >= 1
    for r in res.values():
        assert oracle(type("S", (), {"viewpoints": r.path})) is not None
        assert_valid_move_path(r.path)
    with pytest.raises(ValueError, match="unknown BFS order 'random'; use one of visibility, directions"):
        bfs_search(cache, START, synthesizer=oracle, order="random")
