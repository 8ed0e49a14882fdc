"""Grasp-synthesiser presets (docs/method.md M3.12): "paper" is the default everywhere, "robust" is selectable
from the command line and in a study, and a study folder never mixes rows of two presets."""
import json

import pytest

from avlib import cli
from avlib.grasp.presets import GRASP_PRESETS, grasp_preset
from avlib.grasp.synthesis import GraspConfig
from avlib.study.dispatch import episode_fn_for, run_task, run_task_robust


def test_paper_preset_is_the_default_synthesiser_and_names_agree():
    assert grasp_preset("paper") == GraspConfig()
    robust = grasp_preset("robust")
    # the antipodal quality, the opening and the collision model are the paper's
    for f in ("min_quality", "max_width", "approach_pitches_deg", "finger_allowance", "voxel", "k_normals"):
        assert getattr(robust, f) == getattr(GraspConfig(), f), f
    assert robust != GraspConfig()
    assert cli.GRASP_PRESET_CHOICES == tuple(GRASP_PRESETS)
    assert episode_fn_for("paper") is run_task and episode_fn_for("robust") is run_task_robust
    with pytest.raises(ValueError, match="unknown grasp preset 'sturdy'; use one of: paper, robust"):
        grasp_preset("sturdy")
    with pytest.raises(ValueError, match="unknown grasp preset"):
        episode_fn_for("sturdy")


def test_grasp_command_takes_the_preset(capsys):
    views = "180,25.714;0,45;90,45;180,45;270,45;0,0"
    out = {}
    for preset in ("paper", "robust"):
        assert cli.main(["grasp", "--object", "prism_10x8x4", "--yaw", "20", "--views", views, "--json",
                         "--grasp-preset", preset]) == 0
        out[preset] = json.loads(capsys.readouterr().out)
    for o in out.values():  # a 10x8x4 cm box seen all around has a grasp with either preset
        assert o["grasp"] is not None and o["grasp"]["quality"] >= 150.0 and o["grasp"]["width"] <= 0.08
    # the robust preset's lower height rule keeps more contacts than the paper's 1 cm rule (the flag is used)
    assert out["robust"]["funnel"]["n_curvature_height_ok"] > out["paper"]["funnel"]["n_curvature_height_ok"]


def test_bench_records_the_preset_and_refuses_to_mix_presets(tmp_path, capsys):
    out = str(tmp_path / "robust")
    args = ["bench", "--objects", "prism_10x8x4", "--poses", "1", "--policies", "brick", "--out", out]
    assert cli.main(args + ["--grasp-preset", "robust"]) == 0
    man = json.loads((tmp_path / "robust" / "manifest.json").read_text())
    assert man["episode_fn"].endswith(":run_task_robust")
    capsys.readouterr()
    assert cli.main(args) == 2  # the paper preset into the robust folder
    err = capsys.readouterr().err
    assert "episode function" in err and "new --out folder" in err


def _box_surface(size, z0=0.125, step=0.0075):
    """Voxel-spaced points on the top and the four sides of a box on the table (world m, centred at x, y = 0)."""
    import numpy as np

    sx, sy, sz = size
    xs, ys = (np.arange(-s / 2, s / 2 + 1e-9, step) for s in (sx, sy))
    zs = np.arange(0.0, sz + 1e-9, step)
    pts = [[x, y, z0 + sz] for x in xs for y in ys]
    pts += [[x, s * sy / 2, z0 + z] for x in xs for z in zs for s in (-1, 1)]
    pts += [[s * sx / 2, y, z0 + z] for y in ys for z in zs for s in (-1, 1)]
    return np.asarray(pts, float)


@pytest.mark.parametrize("width", [0.015, 0.03])
def test_planar_pinches_span_the_narrow_side_of_a_flat_bar(width):
    """A 12 cm x `width` x 1.5 cm bar lying flat (a 3 cm one, and one only two voxels wide): every outline pinch
    closes across its width (12 cm exceeds the opening), at a height inside the bar, with the paper's quality
    also by the true side normals; a bar taller than max_height has none."""
    import numpy as np

    from avlib.grasp.planar import planar_pairs

    P = _box_surface((0.12, width, 0.015))
    p1, p2, w, q = planar_pairs(P, 0.0075, 0.08, 150.0, 0.003, 0.03)
    assert len(q) > 0 and (q >= 150.0).all()
    d = p1 - p2
    assert np.allclose(np.abs(d[:, 1]), width, atol=0.008)  # across the width (y), contact to contact
    # with the true side normals (+-y) the quality is 180 - 2 x the line's angle to y: at least the threshold
    assert (180.0 - 2 * np.degrees(np.arctan2(np.abs(d[:, 0]), np.abs(d[:, 1]))) >= 150.0 - 1e-6).all()
    assert np.allclose(w, np.linalg.norm(d, axis=1) + 0.0075)
    assert (p1[:, 2] >= 0.125 + 0.003 - 1e-9).all() and (p1[:, 2] <= 0.125 + 0.015 + 1e-9).all()
    assert np.array_equal(p1[:, 2], p2[:, 2])
    tall = _box_surface((0.12, width, 0.05))
    assert len(planar_pairs(tall, 0.0075, 0.08, 150.0, 0.003, 0.03)[3]) == 0


def test_closing_quality_measures_where_the_fingers_touch_a_thin_plate():
    """Contacts 4 mm inside the long edges of a 6 x 3 x 0.4 cm plate, at its mid-height: the nearest true surface
    is the top or bottom face, 2 mm away (normal vertical, so true_quality says 0 deg), but fingers closing across
    the plate touch its edges, whose normals lie along the closing axis: closing_quality says 180 deg."""
    import numpy as np
    import trimesh

    from avlib.grasp import truth

    plate = trimesh.creation.box(extents=(0.06, 0.03, 0.004))
    T = np.eye(4)
    T[:3, 3] = (0.45, 0.0, 0.127)
    contacts = np.array([[0.45, 0.011, 0.127], [0.45, -0.011, 0.127]])
    assert truth.true_quality(plate.vertices, plate.faces, T, contacts) == pytest.approx(0.0, abs=1e-6)
    assert truth.closing_quality(plate.vertices, plate.faces, T, contacts) == pytest.approx(180.0, abs=1e-3)
    tilted = contacts + np.array([[0.005, 0.0, 0.0], [-0.005, 0.0, 0.0]])  # the line 24.4 deg off the y axis
    q = truth.closing_quality(plate.vertices, plate.faces, T, tilted)
    assert q == pytest.approx(180.0 - 2 * np.degrees(np.arctan2(0.01, 0.022)), abs=1e-3)
    assert np.isnan(truth.closing_quality(plate.vertices, plate.faces, T, contacts + [0.0, 0.0, 0.01]))  # above it


def test_preset_synthesizer_is_one_shared_function_per_preset():
    """The study's synthesiser of a preset: None (the default, the paper's) for "paper"; for "robust" one object per
    process (so a shared ViewCache shares its syntheses) that returns what synthesize with the robust config does."""
    from avlib.geometry import Viewpoint
    from avlib.grasp.synthesis import synthesize
    from avlib.perception.capture import capture
    from avlib.sim.scene import Scene
    from avlib.study.dispatch import preset_synthesizer

    assert preset_synthesizer("paper") is None
    robust = preset_synthesizer("robust")
    assert robust is preset_synthesizer("robust")
    with Scene("prism_10x8x4", yaw_deg=20.0) as scene:
        state = capture(scene, [Viewpoint(180, 180 / 7), Viewpoint(0, 45), Viewpoint(90, 45), Viewpoint(0, 0)]).state
    got, want = robust(state), synthesize(state, grasp_preset("robust"))
    assert (got is None) == (want is None)
    if want is not None:
        assert got.to_json() == want.to_json()
    with pytest.raises(ValueError, match="unknown grasp preset 'sturdy'"):
        preset_synthesizer("sturdy")
