"""Damaged result folders are detected and named, with what to do (issue 13 items 3 and 5): flipped bytes (the
manifest's per-chunk sha256, parquet page checksums), unreadable or foreign chunks, garbled values, a garbage
manifest; moving a damaged chunk aside and rerunning runs exactly its episodes again."""
from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import _fake_episode as fe
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from avlib.study import store
from avlib.study.runner import run_benchmark
from avlib.study.store import DamagedResultsError, load_results
from avlib.study.tasks import make_tasks

ROOT = Path(__file__).resolve().parents[1]


def _tasks(n=4):
    return make_tasks("prism_6x6x6,prism_20x6x5", n, "random,brick")


@pytest.fixture()
def folder(tmp_path) -> Path:
    d = tmp_path / "res"
    run_benchmark(_tasks(), d, episode_fn=fe.fake_episode, progress=False)
    return d


def _part(d: Path) -> Path:
    (p,) = sorted(d.glob("part-*.parquet"))
    return p


def _flip(p: Path, pos: int) -> None:
    b = bytearray(p.read_bytes())
    b[pos] ^= 0x10
    p.write_bytes(bytes(b))


def test_every_chunk_is_recorded_with_its_sha256(folder):
    p = _part(folder)
    rec = store.read_manifest(folder)["parts"]
    assert list(rec) == [p.name]  # the merged chunk only: the ones it replaced are gone
    assert rec[p.name] == {"sha256": hashlib.sha256(p.read_bytes()).hexdigest(), "rows": 16}
    assert store.verify_parts(folder) == 1


@pytest.mark.parametrize("frac", [i / 24 for i in range(24)] + [0.999])
def test_a_flipped_byte_anywhere_is_detected_and_named(folder, frac):
    p = _part(folder)
    _flip(p, int(frac * (p.stat().st_size - 1)))
    with pytest.raises(DamagedResultsError, match=p.name) as e:
        load_results(folder)
    assert "move it out of the folder" in str(e.value)


def test_a_flipped_data_byte_is_caught_by_the_page_checksums_alone(folder):
    p = _part(folder)
    man = json.loads((folder / "manifest.json").read_text())
    del man["parts"]  # as for a chunk written before the manifest recorded checksums
    (folder / "manifest.json").write_text(json.dumps(man))
    col = pq.ParquetFile(p).metadata.row_group(0)
    chunk = next(col.column(i) for i in range(col.num_columns) if col.column(i).path_in_schema == "path")
    start, size = chunk.data_page_offset, chunk.total_compressed_size
    _flip(p, start + int(size * 0.75))  # inside the page data, past its header
    with pytest.raises(DamagedResultsError, match=p.name):
        load_results(folder)


def test_unreadable_foreign_and_garbled_chunks_are_named(folder, tmp_path):
    good = _part(folder)
    bad = folder / "part-0000truncated.parquet"
    bad.write_bytes(good.read_bytes()[:-100])
    with pytest.raises(DamagedResultsError, match="part-0000truncated.parquet cannot be read"):
        load_results(folder)
    bad.unlink()
    pq.write_table(pa.table({"a": [1, 2]}), folder / "part-foreign.parquet")
    with pytest.raises(DamagedResultsError, match="part-foreign.parquet is not an avlib result chunk"):
        load_results(folder)
    (folder / "part-foreign.parquet").unlink()
    t = pq.read_table(good)
    paths = t["path"].to_pylist()
    paths[3] = paths[3][:-3] + ",]"
    g = t.set_column(t.schema.get_field_index("path"), "path", pa.array(paths, pa.string()))
    pq.write_table(g.replace_schema_metadata(t.schema.metadata), good)
    (folder / "manifest.json").write_text(json.dumps({k: v for k, v in store.read_manifest(folder).items()
                                                      if k != "parts"}))
    with pytest.raises(DamagedResultsError, match=f"{good.name} holds a garbled 'path' value in the row of"):
        load_results(folder)


def test_a_garbage_manifest_is_named_with_what_to_do(folder):
    (folder / "manifest.json").write_text("{not json")
    with pytest.raises(DamagedResultsError, match="manifest.json is damaged.*--force"):
        store.read_manifest(folder)
    r = subprocess.run([sys.executable, "-m", "avlib", "report", str(folder), "--figures", str(folder / "f")],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 2 and "manifest.json is damaged" in r.stderr and "Traceback" not in r.stderr


def test_moving_a_damaged_chunk_aside_reruns_exactly_its_rows(tmp_path):
    d, calls = tmp_path / "res", []

    def counting(task, config):
        calls.append(task.key)
        return fe.fake_episode(task, config)

    tasks = _tasks()
    run_benchmark(tasks, d, episode_fn=counting, progress=False, chunk_size=5, compact_at_end=False,
                  schedule="given")
    parts = sorted(d.glob("part-*.parquet"), key=lambda p: p.stat().st_mtime_ns)
    assert len(parts) == 4
    victim = parts[1]
    held = set(pq.read_table(victim)["key"].to_pylist())
    _flip(victim, victim.stat().st_size // 2)
    with pytest.raises(DamagedResultsError, match=f"{victim.name}.*the {len(held)} episodes it held"):
        run_benchmark(tasks, d, episode_fn=counting, progress=False)
    (d / "damaged").mkdir()
    shutil.move(str(victim), d / "damaged" / victim.name)
    calls.clear()
    df = run_benchmark(tasks, d, episode_fn=counting, progress=False)
    assert set(calls) == held and len(calls) == len(held)
    assert len(df) == 16 and df.key.is_unique
