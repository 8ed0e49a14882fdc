"""Execute every notebook headless at smoke size (AVLIB_SMOKE=1), each alone in its own empty output folder, and
check its walk-through structure, its inline figures, its files, its closing sentence and (07) the inline rerun
viewer."""
from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
# notebook -> files (relative to AVLIB_NB_OUT) it must produce, non-empty. 05 and 06 list the benchmark store:
# they run it themselves (resumably) instead of reading notebook 04's.
EXPECTED = {
    "01_scene_and_perception": ["figures/notebooks/01_depth.png", "figures/notebooks/01_cloud.png",
                                "results/notebooks/01_capture.rrd"],
    "02_generate_training_data": ["figures/notebooks/02_labels.png", "results/notebooks/ssl/data.parquet"],
    "03_fit_learned_policies": ["figures/notebooks/03_dqn_smoke_curve.png", "results/notebooks/03_ssl_accuracy.csv"],
    "04_run_benchmark": ["figures/notebooks/04_average_steps.png", "results/notebooks/bench_smoke/manifest.json"],
    "05_classes_and_figures": ["figures/notebooks/05_classes.png", "figures/notebooks/05_fig10.png",
                               "figures/notebooks/05_fig11.png", "results/notebooks/bench_smoke/manifest.json"],
    "06_tables": ["figures/notebooks/06_table1.png", "figures/notebooks/06_table2.png",
                  "results/notebooks/table2_smoke/trials.parquet", "results/notebooks/bench_smoke/manifest.json"],
    "07_rerun_inspection": ["figures/notebooks/07_episode_views.png", "results/notebooks/07_episode.rrd"],
    "08_noise_robustness": ["figures/notebooks/08_noise.png", "results/notebooks/noise_smoke/none/manifest.json",
                            "results/notebooks/noise_smoke/sigma_3mm/manifest.json",
                            "results/notebooks/noise_smoke/summary.csv", "results/notebooks/noise_smoke/truth.parquet"],
}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
VIEWER_TAG = "rerun-viewer"  # the cell of notebook 07 that shows the recording inline
WIDGET_MIME = "application/vnd.jupyter.widget-view+json"
WIDGET_STATE = "application/vnd.jupyter.widget-state+json"


def _read(name: str):
    return nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)


def _tags(cell) -> list[str]:
    return cell.get("metadata", {}).get("tags", [])


def test_every_notebook_is_listed():
    assert sorted(p.stem for p in NB_DIR.glob("[0-9][0-9]_*.py")) == sorted(EXPECTED)
    for name in EXPECTED:
        ipynb = NB_DIR / f"{name}.ipynb"
        assert ipynb.exists(), f"generate it: jupytext --to ipynb notebooks/{name}.py"
        nb = _read(name)
        assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit without outputs"


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_notebook_reads_as_a_walk_through(name):
    """Introduction naming the paper's part, parameters from avlib.study.presets, markdown before every step,
    and a closing result cell."""
    cells = _read(name).cells
    intro = cells[0]
    assert intro.cell_type == "markdown" and intro.source.startswith("# ") and "paper" in intro.source.lower()
    params = [i for i, c in enumerate(cells) if "parameters" in _tags(c)]
    assert params == [1], f"{name}: the parameters cell must follow the introduction"
    src = cells[1].source
    assert "AVLIB_SMOKE" in src and "presets." in src, f"{name}: parameters must come from avlib.study.presets"
    assert "os.environ" not in src, f"{name}: a copied parameter block (use avlib.study.presets)"
    # cell 2 holds the imports; every later code cell is a step and directly follows its markdown
    for i in range(3, len(cells)):
        if cells[i].cell_type == "code":
            assert cells[i - 1].cell_type == "markdown", f"{name}: code cell {i} has no markdown before it"
    assert cells[-2].cell_type == "markdown" and cells[-2].source.startswith("## Result"), name
    assert cells[-1].cell_type == "code" and "paper" in cells[-1].source.lower(), name
    if name == "07_rerun_inspection":
        viewer = [c for c in cells if VIEWER_TAG in _tags(c)]
        assert len(viewer) == 1 and "Viewer" in viewer[0].source
        assert any("rerun " in c.source and ".rrd" in c.source for c in cells if c.cell_type == "markdown"), \
            "07 must say how to open the .rrd in the desktop viewer"


def _stdout(cell) -> str:
    return "".join(o.get("text", "") for o in cell.get("outputs", []) if o.get("output_type") == "stream"
                   and o.get("name") == "stdout")


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_notebook_runs_alone(name, tmp_path, monkeypatch):
    """Each notebook runs in its own empty output folder (so 05 and 06 cannot lean on 04's benchmark)."""
    if name == "07_rerun_inspection" and importlib.util.find_spec("rerun_notebook") is None:
        pytest.fail("notebook 07 needs rerun-notebook (the `notebook` extra of rerun-sdk 0.41) for the inline "
                    "viewer: pip install rerun-notebook==0.41.0")
    out = tmp_path / "nb_out"
    out.mkdir()
    assert not any(out.iterdir())
    monkeypatch.setenv("AVLIB_SMOKE", "1")
    monkeypatch.setenv("AVLIB_NB_OUT", str(out))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = _read(name)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NB_DIR)}})
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError on any cell error
    print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            assert o.get("output_type") != "error", f"{name}: {o.get('ename')}: {o.get('evalue')}"
    for rel in EXPECTED[name]:
        p = out / rel
        assert p.is_file() and p.stat().st_size > 0, f"{name} did not write {rel}"
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == PNG_MAGIC
    shown = sum("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    pngs = sum(rel.endswith(".png") for rel in EXPECTED[name])
    assert shown >= pngs, f"{name}: {pngs} figures written but {shown} shown inline"
    result = _stdout(nb.cells[-1])
    assert result.startswith("Result (smoke-size run") and "paper" in result, f"{name}: closing cell: {result!r}"
    if name == "07_rerun_inspection":
        _check_inline_viewer(nb)


def _check_inline_viewer(nb) -> None:
    """The viewer cell displayed rerun's notebook widget, with the viewer embedded (no network needed)."""
    cell = next(c for c in nb.cells if VIEWER_TAG in _tags(c))
    shown = [o["data"][WIDGET_MIME]["model_id"] for o in cell.get("outputs", []) if WIDGET_MIME in o.get("data", {})]
    assert shown, f"the rerun viewer cell displayed no widget: {cell.get('outputs')}"
    state = nb.metadata["widgets"][WIDGET_STATE]["state"]
    viewers = [m["state"] for m in state.values() if m["model_module"] == "anywidget" and "_esm" in m["state"]]
    assert len(viewers) == 1, "expected one rerun_notebook.Viewer widget"
    esm = viewers[0]["_esm"]
    assert not esm.startswith(("http://", "https://")) and len(esm) > 1_000_000, \
        "the viewer must be embedded (RERUN_NOTEBOOK_ASSET=inline), not fetched from the network"
