"""The no-revisit rule of the learned policies (avlib.policies.revisit)."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from _states import fake_state

from avlib.config import ViewsphereConfig
from avlib.geometry import Viewpoint, move, move_with_fallback
from avlib.learning.dqn import save_model
from avlib.policies import NO_REVISIT, PolicyError, available_policies, make_policy, models
from avlib.policies.qnetwork import QNetwork
from avlib.policies.revisit import NoRevisit, arc_deg, first_new, ranked

START = Viewpoint(180.0, 180.0 / 7.0)
VCFG = ViewsphereConfig()


class _Scripted:
    """A scoring policy with fixed scores (a stand-in for a learned model)."""

    name = "scripted"

    def __init__(self, scores):
        self.s = np.asarray(scores, float)
        self.resets: list[int] = []

    def reset(self, seed: int) -> None:
        self.resets.append(seed)

    def scores(self, state, path):
        return self.s


def test_arc_between_viewpoints_is_the_move_step():
    assert arc_deg(START, START) == pytest.approx(0.0, abs=1e-6)
    for d in range(8):  # every compass move is a great-circle arc of one step
        assert arc_deg(START, move(START, d)) == pytest.approx(VCFG.step_deg, abs=1e-6)


def test_ranked_puts_the_argmax_first_and_breaks_ties_by_index():
    s = np.array([0.1, 3.0, 3.0, -np.inf, 2.0, 0.0, 0.0, 1.0])
    order = ranked(s)
    assert order[0] == int(np.argmax(s)) == 1
    assert order == [1, 2, 4, 7, 0, 5, 6, 3]
    with pytest.raises(PolicyError, match="8 direction scores"):
        ranked(np.zeros(7))


def test_a_move_straight_back_is_a_revisit_and_the_next_best_direction_is_taken():
    """N then S returns to the start (within 1e-6 deg): with S scored best, the rule takes the second-best
    direction, which lands a full step from every viewpoint visited."""
    north = move(START, "N")
    back = move(north, "S")
    assert arc_deg(back, START) < 1e-6
    path = [START, north]
    pol = NoRevisit(_Scripted([0, 0, 0, 0, 5.0, 0, 4.0, 0]))  # S best, then W
    d = pol.choose(None, path)
    assert d == 6
    target, _ = move_with_fallback(north, d, VCFG)
    assert min(arc_deg(target, v) for v in path) >= pol.min_sep_deg


def test_the_cycle_over_the_pole_is_broken():
    """The cycle the paper's learned policies fell into on the bowl (results/paper12): NE three times from the
    start takes the camera over the pole, then NW lands 0.6 deg from the viewpoint before the current one (not exactly
    on it: the moves are great-circle arcs). The rule refuses that move; with no separation it is allowed."""
    path = [START]
    for _ in range(3):
        path.append(move(path[-1], "NE"))
    nw = move(path[-1], "NW")
    assert 0.0 < arc_deg(nw, path[-2]) < 0.5 * VCFG.step_deg
    assert first_new([7, 0], path, VCFG, 10.0) == 0
    assert first_new([7, 0], path, VCFG, 0.0) == 7


def test_every_direction_a_revisit_keeps_the_inner_choice():
    cur = Viewpoint(180.0, 45.0)
    targets = [move_with_fallback(cur, d, VCFG)[0] for d in range(8)]
    path = targets + [cur]  # every neighbour already visited
    scores = np.array([0.0, 1.0, 2.0, 7.0, 3.0, 4.0, 5.0, 6.0])  # SE best
    assert NoRevisit(_Scripted(scores)).choose(None, path) == 3
    with pytest.raises(PolicyError, match="NaN"):
        NoRevisit(_Scripted([np.nan] + [0.0] * 7)).choose(None, [cur])


def test_invalid_moves_are_judged_where_the_fallback_lands():
    """At the polar limit a move down is invalid; the engine's fallback decides where it lands, and that
    viewpoint is what must be new."""
    cur = Viewpoint(180.0, 80.0)
    d_down = next(d for d in range(8) if move(cur, d).polar > VCFG.max_polar_deg)
    landed, taken = move_with_fallback(cur, d_down, VCFG)
    assert taken != d_down
    order = [d_down, (d_down + 4) % 8]
    assert first_new(order, [landed, cur], VCFG, 10.0) == order[1]
    assert first_new(order, [cur], VCFG, 10.0) == d_down


def test_reset_reaches_the_inner_policy_and_bad_separations_are_refused():
    inner = _Scripted(np.zeros(8))
    pol = NoRevisit(inner, min_sep_deg=5.0)
    pol.reset(7)
    assert inner.resets == [7] and pol.name == "scripted_nr" and pol.min_sep_deg == 5.0
    with pytest.raises(PolicyError, match="min_sep_deg"):
        NoRevisit(inner, min_sep_deg=VCFG.step_deg)

    class NoScores:
        name = "x"

    with pytest.raises(PolicyError, match="scores all 8 directions"):
        NoRevisit(NoScores())


def test_registered_variants_rank_the_models_own_decision_first(tmp_path, monkeypatch):
    """Each "<name>_nr" wraps <name> with the same model: the inner argmax is its choice on a fresh path, and its
    scores' argmax is exactly what the paper's policy decides."""
    torch.manual_seed(0)
    save_model(tmp_path / "dqn" / "dqn.pt", QNetwork(52, 8), {})
    monkeypatch.setenv("AVLIB_MODELS", str(tmp_path))
    assert {f"{n}_nr" for n in NO_REVISIT} <= set(available_policies())
    inner, nr = make_policy("dqn"), make_policy("dqn_nr")
    assert nr.name == "dqn_nr"
    for s in range(5):
        st = fake_state(s)
        best = inner.choose(st, [START])
        assert nr.choose(st, [START]) == best  # nothing visited nearby: the model's own choice
        # with the viewpoint the model's choice lands on already visited, the next-ranked direction
        path = [move(START, best), START]
        second = ranked(inner.q_values(st, START))[1]
        assert nr.choose(st, path) == second != best
    with pytest.raises(PolicyError, match="epsilon"):
        make_policy("dqn_nr", epsilon=0.1)
    files = models.model_files(["dqn", "dqn_nr", "random"])
    assert set(files) == {"dqn", "dqn_nr"} and files["dqn"] == files["dqn_nr"]
    assert files["dqn"]["path"] == str(tmp_path / "dqn" / "dqn.pt")  # the model saved here, not the committed one


def test_ssl_scores_argmax_is_the_prediction(tmp_path):
    import pandas as pd

    from avlib.learning import fitting, selfsup

    rng = np.random.default_rng(0)
    centres = rng.normal(0, 6, (8, 52))
    y = rng.integers(0, 8, 300)
    X = centres[y] + rng.normal(0, 1, (300, 52))
    df = pd.DataFrame({"object": "prism_10x8x4", "pose_number": np.arange(300) // 5, "pose_index": 0,
                       "yaw_deg": 0.0, "home_node": np.arange(300) % 5, "home_depth": 1, "label": y, "steps": 1,
                       "quality": 1.0, "home_path": "[]", "path_dirs": "[]"})
    selfsup.write_data(pd.concat([df, pd.DataFrame(X, columns=list(selfsup.STATE_COLUMNS))], axis=1),
                       tmp_path / selfsup.DATA_FILE)
    fitting.train_all(tmp_path)
    for kind in models.SSL_KINDS:
        pol = make_policy(kind, model=tmp_path)
        nr = make_policy(f"{kind}_nr", model=tmp_path, min_sep_deg=5.0)
        assert nr.min_sep_deg == 5.0
        for s in range(5):
            st = fake_state(s)
            sc = pol.scores(st, [START])
            assert sc.shape == (8,) and int(np.argmax(sc)) == pol.choose(st, [START]) == nr.choose(st, [START])
            best = pol.choose(st, [START])
            assert nr.choose(st, [move(START, best), START]) == ranked(sc)[1]
        # without the folded affine form the decision function gives the same ranking
        pol._affine = None
        st = fake_state(9)
        assert int(np.argmax(pol.scores(st, [START]))) == pol.choose(st, [START])


def _near_moves(rec, sep: float) -> list[bool]:
    """Per move of an episode: does it land within `sep` deg of an earlier viewpoint of the path?"""
    return [min(arc_deg(rec.path[k], v) for v in rec.path[:k]) < sep for k in range(1, len(rec.path))]


@pytest.mark.parametrize("name", ["pca_lr_nr", "dqn_double_nr"])
def test_episode_with_the_committed_models_never_returns_near_a_visited_viewpoint(name):
    """In real episodes (committed models, the engine's fallback for invalid moves) every move of a no-revisit
    policy lands at least half a step from every earlier viewpoint, unless all 8 directions would have; on the
    same poses the paper's policy with the same model does return near a visited viewpoint."""
    from avlib.episode.engine import ViewCache, run_episode
    from avlib.sim.scene import Scene
    from avlib.study.tasks import pose_set

    pol, inner = make_policy(name), make_policy(name.removesuffix("_nr"))
    moves = inner_near = 0
    for ps in pose_set("gasket", 3, 0):  # a training object that no policy solves: episodes of 5 moves
        with Scene(ps.object, yaw_deg=ps.yaw_deg, pose_index=ps.pose_index) as scene:
            cache = ViewCache(scene)
            rec = run_episode(scene, pol, seed=0, cache=cache)
            inner_near += sum(_near_moves(run_episode(scene, inner, seed=0, cache=cache), pol.min_sep_deg))
        for k, near in enumerate(_near_moves(rec, pol.min_sep_deg), start=1):
            seen = rec.path[:k]
            every = all(min(arc_deg(move_with_fallback(seen[-1], d, VCFG)[0], v) for v in seen) < pol.min_sep_deg
                        for d in range(8))
            assert not near or every, (name, ps, k)
            moves += 1
    assert moves >= 10
    if inner_near == 0:
        pytest.skip(f"{inner.name} (the committed model) never returns near a visited viewpoint on these poses: "
                    "the check above did not exercise the rule")


def test_ssl_scores_of_a_model_that_never_saw_some_directions(tmp_path):
    """A PCA model fitted on three of the eight directions scores the other five -inf, its argmax is its
    prediction, and the no-revisit rule reaches them only after every direction the model knows."""
    from avlib.learning import fitting

    rng = np.random.default_rng(1)
    classes = np.array([1, 4, 6])
    centres = rng.normal(0, 6, (3, 52))
    k = rng.integers(0, 3, 200)
    X = centres[k] + rng.normal(0, 1, (200, 52))
    for kind in models.SSL_KINDS:
        pol = make_policy(kind, model=fitting.fit(kind, X, classes[k], 0.85))
        for i in range(5):
            sc = pol.scores(fake_state(i), [START])
            assert np.isinf(sc[[0, 2, 3, 5, 7]]).all() and np.isfinite(sc[classes]).all()
            assert int(np.argmax(sc)) == pol.choose(fake_state(i), [START]) in classes
            assert set(ranked(sc)[:3]) == set(classes.tolist())


def test_a_users_scoring_policy_registered_under_the_rule_as_docs_extending_shows():
    """docs/extending.md: a registered NoRevisit(MyPolicy) gets the registered name and the rule."""
    from avlib.policies import register_policy, unregister_policy

    register_policy("mine_nr", lambda config=None, **kw: NoRevisit(_Scripted([0, 0, 0, 0, 5.0, 0, 4.0, 0]), config))
    try:
        pol = make_policy("mine_nr")
        north = move(START, "N")
        assert pol.name == "mine_nr"
        assert pol.choose(None, [START]) == 4  # S from the start: new
        assert pol.choose(None, [START, north]) == 6  # S from north: back to the start, so W
    finally:
        unregister_policy("mine_nr")
