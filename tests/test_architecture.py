"""The package's shape: no import cycles (imports inside functions count), no module over 600 lines, and every
docstring reference into docs/ names a file and an M-section that exist."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "avlib"


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles_also_counting_imports_inside_functions():
    grimp = pytest.importorskip("grimp")  # installed with import-linter (make venv)
    g = grimp.build_graph("avlib")
    graph = {m: set(g.find_modules_directly_imported_by(m)) for m in g.modules}
    assert _cycles(graph) == []


def test_no_module_over_600_lines():
    long = {str(p.relative_to(ROOT)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 600}
    assert long == {}


def test_docstring_references_point_into_the_repository():
    sections = set(re.findall(r"^#{2,4} (M\d+(?:\.\d+)*)\b", (ROOT / "docs" / "method.md").read_text(), re.M))
    assert {"M2.6", "M3.4", "M4.3", "M6.4", "M7.2"} <= sections
    outside = ("original_system" + ".md", "design" + ".md")  # the reference files that are not in the repository
    refs: set[tuple[str, str]] = set()
    for p in list(PACKAGE.rglob("*.py")) + list((ROOT / "tests").glob("*.py")):
        text = p.read_text()
        assert not any(name in text for name in outside), f"{p}: cites a file outside the repository"
        for doc, tail in re.findall(r"docs/([a-z_]+\.md)((?: M\d+(?:\.\d+)*(?:-M\d+(?:\.\d+)*)?(?:, M\d+(?:\.\d+)*)*)?)",
                                    text):
            assert (ROOT / "docs" / doc).is_file(), f"{p}: docs/{doc} does not exist"
            refs.update((str(p.name), m) for m in re.findall(r"M\d+(?:\.\d+)*", tail))
    missing = sorted((f, m) for f, m in refs if m not in sections)
    assert missing == [] and len(refs) > 20


def test_every_lazy_public_name_resolves_to_its_submodule():
    """Each subpackage's public names (avlib.exports) are the objects its submodules define, and dir() lists them."""
    import importlib

    for pkg in ("sim", "perception", "grasp", "episode", "study", "learning", "metrics"):
        package = importlib.import_module(f"avlib.{pkg}")
        assert sorted(package.__all__) == sorted(package._EXPORTS) and set(package.__all__) <= set(dir(package))
        for name, module in package._EXPORTS.items():
            assert getattr(package, name) is getattr(importlib.import_module(f"avlib.{pkg}.{module}"), name)
        with pytest.raises(AttributeError):
            package.no_such_name  # noqa: B018 - the access is the test


def test_light_modules_do_not_import_the_simulator():
    """Looking up object ids and presets (what the command line needs to start) imports neither pybullet nor
    open3d nor the study runner: the subpackages' names are imported on first use."""
    import subprocess
    import sys

    code = ("import sys, avlib.cli, avlib.sim.objects, avlib.study.presets, avlib.perception.cloud; "
            "avlib.cli.build_parser(); print(sorted(m for m in ('pybullet', 'open3d', 'avlib.sim.scene', "
            "'avlib.study.runner', 'avlib.perception.capture') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"
