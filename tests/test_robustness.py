"""The depth-noise study (avlib.study.robustness, avlib.metrics.robustness) and the ground-truth grasp check
(avlib.grasp.truth)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from avlib.config import paper
from avlib.geometry import Viewpoint
from avlib.grasp.synthesis import GraspConfig, synthesize
from avlib.grasp.truth import box_intrusions, collides_with_truth, grasp_from_json, surface_samples
from avlib.metrics.robustness import breaking_points, noise_markdown, noise_summary, robustness_figure
from avlib.perception.capture import capture
from avlib.sim.noise import apply_noise
from avlib.sim.scene import Scene
from avlib.study.robustness import CLEAN, check_against_truth, level_config, level_dir, run_robustness
from avlib.study.store import load_results

START = Viewpoint(180.0, 180.0 / 7.0)
AROUND = [START] + [Viewpoint(a, 45.0) for a in range(0, 360, 45)] + [Viewpoint(0.0, 0.0)]


def test_a_level_in_mm_is_that_sigma_at_the_viewsphere_radius():
    """2 mm: the (clipped) Gaussian moves a surface at the 0.40 m radius by at most 2 mm and reaches the clip."""
    cfg = level_config(2.0, models=())
    assert cfg.noise.models == ("gaussian",)
    z = np.full((120, 160), paper().viewsphere.radius)
    dz = np.abs(apply_noise(z, cfg.camera.K, cfg.noise, np.random.default_rng(0)) - z)
    assert dz.max() <= 0.002 + 1e-12
    assert np.mean(dz > 0.0019) > 0.25  # N(0, 1) is beyond +-0.95 sigma 34 % of the time, clipped to sigma
    assert level_config(0.0).noise.models == ("dexnet", "grazing")
    assert level_config(None).noise.models == ()
    with pytest.raises(ValueError, match="sigma_mm"):
        level_config(-1.0)


def test_noisy_views_differ_from_clean_ones_and_repeat_exactly():
    vp = Viewpoint(135.0, 45.0)
    with Scene("prism_10x8x4", yaw_deg=30.0) as clean, Scene("prism_10x8x4", yaw_deg=30.0,
                                                             config=level_config(3.0)) as noisy:
        d0, _ = clean.render(vp)
        d1, _ = noisy.render(vp)
        d2, _ = noisy.render(vp)
    assert np.array_equal(d1, d2, equal_nan=True)
    both = np.isfinite(d0) & np.isfinite(d1)
    assert both.sum() > 1000 and np.abs(d1 - d0)[both].max() > 1e-3
    assert np.isnan(d1).sum() > np.isnan(d0).sum()  # the grazing model drops pixels


def test_the_reference_level_is_the_paper_simulation_and_reruns_add_nothing(tmp_path):
    from avlib.study.runner import run_benchmark
    from avlib.study.tasks import make_tasks

    grid = (["prism_6x6x6"], 2, ["brick"])
    df = run_robustness(*grid, tmp_path / "noise", levels=(2.0,), progress=False)
    assert sorted(df["noise"].unique()) == sorted([CLEAN, "2 mm"]) and len(df) == 4
    ref = run_benchmark(make_tasks(*grid), tmp_path / "paper", progress=False)
    mine = df[df["noise"] == CLEAN].set_index("key").sort_index()
    ref = ref.set_index("key").sort_index()
    assert mine["steps"].tolist() == ref["steps"].tolist()
    assert mine["path"].map(str).tolist() == ref["path"].map(str).tolist()
    again = run_robustness(*grid, tmp_path / "noise", levels=(2.0,), progress=False)
    assert len(again) == 4 and len(load_results(level_dir(tmp_path / "noise", 2.0))) == 2
    assert again.sort_values(["noise", "key"])["steps"].tolist() == df.sort_values(["noise", "key"])["steps"].tolist()
    with pytest.raises(ValueError, match="sigma_mm"):  # a bad level is refused before any level is run
        run_robustness(*grid, tmp_path / "bad", levels=(1.0, -1.0), progress=False)
    with pytest.raises(ValueError, match="repeat"):
        run_robustness(*grid, tmp_path / "bad", levels=(2.0, 2.0000001), progress=False)
    assert not (tmp_path / "bad").exists()
    # the truth check: a nullable flag on exactly the episodes with a grasp, by position (repeated index labels)
    twice = pd.concat([df, df])
    checked = check_against_truth(twice, progress=False)
    assert str(checked["grasp_collides"].dtype) == "boolean" and checked.index.equals(twice.index)
    found = (checked["success"].astype(bool) & checked["grasp"].notna()).to_numpy()
    assert found.any() and (checked["grasp_collides"].notna().to_numpy() == found).all()
    assert not checked["grasp_collides"][found].any()  # brick on a 6 cm cube, clean or at 2 mm: clear


def test_a_grasp_found_from_all_around_is_clear_of_the_true_surface_and_one_pushed_in_is_not():
    with Scene("prism_10x8x4", yaw_deg=30.0) as scene:
        g = synthesize(capture(scene, AROUND).state, GraspConfig())
        samples = surface_samples(scene.mesh.vertices, scene.mesh.faces, scene.object_pose, 20000)
    assert g is not None
    assert not collides_with_truth(g, samples)
    stored = grasp_from_json(g.to_json())
    assert np.allclose(stored.hand_pose, g.hand_pose) and stored.width == g.width
    pushed = grasp_from_json(g.to_json())
    shift = 0.05 * g.approach  # 5 cm further along the approach: the palm enters the 4-10 cm prism
    pushed.hand_pose[:3, 3] += shift
    pushed.centre[:] = pushed.centre + shift
    counts = box_intrusions(pushed, samples)
    assert sum(counts.values()) > 100, counts


def _table(rows):
    return pd.DataFrame(rows, columns=["object", "policy", "noise", "noise_mm", "success", "steps"])


def test_breaking_points_name_the_first_level_that_costs_steps():
    rows = []
    # rows in neither label nor numeric order: "10 mm" sorts before "2 mm" as text
    for lv, mm, s_bfs, s_h in [("10 mm", 10.0, 2, 6), ("0 mm", 0.0, 1, 1), (CLEAN, np.nan, 1, 1), ("2 mm", 2.0, 1, 2)]:
        for _ in range(4):
            rows.append(("o", "bfs", lv, mm, True, s_bfs))
            rows.append(("o", "heuristic3d", lv, mm, s_h < 6, s_h))
    summary = noise_summary(_table(rows))
    assert list(dict.fromkeys(summary["noise"])) == [CLEAN, "0 mm", "2 mm", "10 mm"]
    bp = breaking_points(summary).set_index("policy")
    assert bp.loc["bfs", "breaks_at_mm"] == 10.0 and bp.loc["heuristic3d", "breaks_at_mm"] == 2.0
    assert bp.loc["heuristic3d", "steps_there"] == 2.0
    md = noise_markdown(summary)
    assert "| heuristic3d | 1.00 (100 %) | 1.00 (100 %) | 2.00 (100 %) | 6.00 (0 %) |" in md
    with pytest.raises(ValueError, match="pooled summary"):
        breaking_points(noise_summary(_table(rows), by_object=True))
    with pytest.raises(ValueError, match="noise-free reference"):
        breaking_points(summary[summary["noise"] != CLEAN])
    with pytest.raises(ValueError, match="no rows"):
        noise_summary(_table([]))


def test_the_share_of_colliding_grasps_ignores_episodes_without_a_grasp():
    rows = [("o", "bfs", lv, mm, ok, 1 if ok else 6) for lv, mm in [(CLEAN, np.nan), ("1 mm", 1.0)]
            for ok in (True, True, False)]
    flags = [False, False, None, True, False, None]
    for col in (pd.array(flags, dtype="boolean"), pd.Series([pd.NA if f is None else f for f in flags], dtype=object)):
        summary = noise_summary(_table(rows).assign(grasp_collides=col))
        assert summary["colliding"].tolist() == [0.0, 0.5]
    assert "| bfs | 2.67 (67 %, 0 % cut) | 2.67 (67 %, 50 % cut) |" in noise_markdown(summary)


def test_the_figure_is_written(tmp_path):
    rows = [("o", p, lv, mm, True, 1) for p in ("bfs", "brick") for lv, mm in [(CLEAN, np.nan), ("1 mm", 1.0)]]
    robustness_figure(_table(rows), tmp_path / "f.png")
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_noise_study_runs_the_best_learned_policy_of_the_committed_study():
    """presets.NOISE_LEARNED is the learned policy (the paper's three and the registered variants) with the fewest
    average steps (failures = 6) over every episode of results/paper12."""
    from avlib.metrics.tables import average_steps
    from avlib.reproduce import LEARNED
    from avlib.study import presets

    df = load_results(presets.committed("paper12"))
    avg = average_steps(df[df["policy"].isin(LEARNED)], by=("policy",), measure="moves").set_index("policy")
    assert len(avg) >= 3
    assert avg["average_steps"].idxmin() == presets.NOISE_LEARNED, avg["average_steps"].to_dict()
    assert presets.NOISE_LEARNED in presets.noise_study(False).study.policies


def test_true_normals_and_quality_measure_the_mesh():
    """On the 10x8x4 cm prism: a point 1 cm above the top face is 1 cm from the mesh with a vertical normal there,
    and two contacts on opposite side faces, straight across, have the ideal quality of 180 deg."""
    from avlib.grasp.truth import true_normals, true_quality

    with Scene("prism_10x8x4", yaw_deg=0.0) as scene:
        V, F, T = scene.mesh.vertices, scene.mesh.faces, scene.object_pose
        S = surface_samples(V, F, T, 2000)
    top, centre = S[:, 2].max(), S.mean(axis=0)
    n, d = true_normals(V, F, T, np.array([[centre[0], centre[1], top + 0.01]]))
    assert d[0] == pytest.approx(0.01, abs=1e-4) and abs(n[0, 2]) == pytest.approx(1.0, abs=1e-6)
    lo, hi = S.min(axis=0), S.max(axis=0)
    across = np.array([[lo[0], centre[1], centre[2]], [hi[0], centre[1], centre[2]]])
    assert true_quality(V, F, T, across) == pytest.approx(180.0, abs=0.5)
    tilted = across + np.array([[0.0, -0.02, 0.0], [0.0, 0.02, 0.0]])  # the axis 22 deg off both normals
    assert true_quality(V, F, T, tilted) < 140.0
    with pytest.raises(ValueError, match="not a stored grasp"):
        grasp_from_json({"width": 0.05})


def test_signed_distance_is_negative_inside_the_prism_and_the_gap_outside():
    """The 10x8x4 cm prism lying flat: its centre is 2 cm inside (half the 4 cm height), a point 1 cm above its top
    is 1 cm outside."""
    from avlib.grasp.truth import signed_distance

    with Scene("prism_10x8x4", yaw_deg=0.0) as scene:
        V, F, T = scene.mesh.vertices, scene.mesh.faces, scene.object_pose
        S = surface_samples(V, F, T, 2000)
    c = 0.5 * (S.min(axis=0) + S.max(axis=0))
    d = signed_distance(V, F, T, np.array([c, [c[0], c[1], S[:, 2].max() + 0.01]]))
    assert d[0] == pytest.approx(-0.02, abs=5e-4) and d[1] == pytest.approx(0.01, abs=1e-4)
