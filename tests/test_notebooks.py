"""Execute every notebook headless at smoke size (AVLIB_SMOKE=1) and check its figures and recordings."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
# notebook -> files (relative to AVLIB_NB_OUT) it must produce, non-empty
EXPECTED = {
    "01_scene_and_perception": ["figures/notebooks/01_depth.png", "figures/notebooks/01_cloud.png",
                                "results/notebooks/01_capture.rrd"],
    "02_generate_training_data": ["figures/notebooks/02_labels.png", "results/notebooks/ssl/data.parquet"],
    "03_fit_learned_policies": ["figures/notebooks/03_dqn_smoke_curve.png", "results/notebooks/03_ssl_accuracy.csv"],
    "04_run_benchmark": ["figures/notebooks/04_average_steps.png"],
    "05_classes_and_figures": ["figures/notebooks/05_classes.png", "figures/notebooks/05_fig10.png",
                               "figures/notebooks/05_fig11.png"],
    "06_tables": ["figures/notebooks/06_table1.png", "figures/notebooks/06_table2.png",
                  "results/notebooks/table2_smoke/trials.parquet"],
    "07_rerun_inspection": ["figures/notebooks/07_episode_views.png", "results/notebooks/07_episode.rrd"],
}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_every_notebook_is_listed():
    assert sorted(p.stem for p in NB_DIR.glob("[0-9][0-9]_*.py")) == sorted(EXPECTED)
    for name in EXPECTED:
        ipynb = NB_DIR / f"{name}.ipynb"
        assert ipynb.exists(), f"generate it: jupytext --to ipynb notebooks/{name}.py"
        nb = nbformat.read(ipynb, as_version=4)
        assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# ")
        params = [c for c in nb.cells if "parameters" in c.get("metadata", {}).get("tags", [])]
        assert len(params) == 1 and "AVLIB_SMOKE" in params[0].source
        assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit without outputs"


@pytest.fixture(scope="module")
def nb_out(tmp_path_factory):
    return tmp_path_factory.mktemp("nb_out")


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECTED))  # in order: 05/06 reuse the benchmark of 04 (or re-run it)
def test_notebook_runs(name, nb_out, monkeypatch):
    monkeypatch.setenv("AVLIB_SMOKE", "1")
    monkeypatch.setenv("AVLIB_NB_OUT", str(nb_out))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NB_DIR)}})
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError on any cell error
    print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            assert out.get("output_type") != "error", f"{name}: {out.get('ename')}: {out.get('evalue')}"
    for rel in EXPECTED[name]:
        p = nb_out / rel
        assert p.is_file() and p.stat().st_size > 0, f"{name} did not write {rel}"
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == PNG_MAGIC
