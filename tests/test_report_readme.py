"""The comparison with the paper in a results folder (comparison.md) and in a README between markers."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_report import episodes, write_results

from avlib.cli import main
from avlib.metrics.report import BEGIN, END, ReportError, check_readme, replace_marked

README = f"# Title\n\nIntro text.\n\n## Results vs the paper\n\n{BEGIN}\nplaceholder\n{END}\n\n## After\n\nMore.\n"


def results(tmp_path: Path, commit: str = "abc1234") -> Path:
    d = write_results(tmp_path / "res", episodes())
    man = {"format": "avlib-bench/1", "code_version": {"avlib": "0.1.0", "git": commit},
           "runs": [{"code_version": {"avlib": "0.1.0", "git": commit}, "new_rows": 48}]}
    (d / "manifest.json").write_text(json.dumps(man))
    return d


def test_replace_marked_keeps_the_rest_and_is_idempotent():
    once = replace_marked(README, "new\n\ntables\n")
    assert once == README.replace("placeholder", "new\n\ntables")
    assert replace_marked(once, "new\n\ntables\n") == once
    with pytest.raises(ReportError, match="missing"):
        replace_marked("no markers here\n", "x")
    with pytest.raises(ReportError, match="reversed"):
        replace_marked(f"{END}\n{BEGIN}\n", "x")
    with pytest.raises(ReportError, match="2 and 1 times"):
        replace_marked(f"{BEGIN}\n{BEGIN}\n{END}\n", "x")


def test_report_writes_comparison_into_the_readme(tmp_path, capsys):
    d = results(tmp_path)
    readme = tmp_path / "README.md"
    readme.write_text(README)
    assert main(["report", str(d), "--figures", str(tmp_path / "f"), "--readme", str(readme)]) == 0
    text = readme.read_text()
    head, tail = README.split(BEGIN)[0], README.split(END)[1]
    assert text.startswith(head + BEGIN) and text.endswith(END + tail)  # outside the markers: unchanged
    block = text.split(BEGIN)[1].split(END)[0]
    assert "placeholder" not in block
    assert "by `python -m avlib report res --readme README.md` from `res` (48 episodes" in block
    assert "commit `abc1234`" in block
    for heading in ("Difficulty classes", "Average steps per object and policy", "Figure 11", "Table 1"):
        assert f"### {heading}" in block
    assert "**3 of 3 agree**" in block  # 003 hard, 025 easy, 035 medium as in the paper
    cmp = (d / "comparison.md").read_text()
    assert cmp.startswith("# Results vs the paper") and block.split("\n\n", 2)[2] in cmp  # the same tables
    out = capsys.readouterr().out
    assert "comparison tables updated" in out
    assert main(["report", str(d), "--figures", str(tmp_path / "f"), "--readme", str(readme)]) == 0
    assert readme.read_text() == text  # idempotent
    assert "comparison tables unchanged" in capsys.readouterr().out


@pytest.mark.parametrize("content", ["# README without markers\n", f"{END}\n{BEGIN}\n", None])
def test_readme_without_markers_exits_2_before_writing(tmp_path, capsys, content):
    d = results(tmp_path)
    readme = tmp_path / "README.md"
    if content is not None:
        readme.write_text(content)
    assert main(["report", str(d), "--figures", str(tmp_path / "f"), "--readme", str(readme)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1 and "Traceback" not in err
    assert ("markers" in err) if content is not None else ("does not exist" in err)
    assert not (d / "comparison.md").exists()  # checked before any output
    if content is not None:
        assert readme.read_text() == content


def test_several_commits_are_named(tmp_path, capsys):
    d = results(tmp_path)
    man = json.loads((d / "manifest.json").read_text())
    man["runs"].append({"code_version": {"git": "def5678"}, "new_rows": 2})
    (d / "manifest.json").write_text(json.dumps(man))
    assert main(["report", str(d), "--figures", str(tmp_path / "f")]) == 0
    assert "come from 2 commits (abc1234, def5678)" in capsys.readouterr().out
    assert "commits `abc1234`, `def5678` (rows from several commits)" in (d / "comparison.md").read_text()


def test_the_projects_readme_has_the_markers():
    assert check_readme(Path(__file__).resolve().parents[1] / "README.md")
