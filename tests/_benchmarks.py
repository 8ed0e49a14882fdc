"""Loading the scripts of benchmarks/ in tests (they are not a package)."""
from __future__ import annotations

from pathlib import Path


def load_benchmark(name: str):
    """The module benchmarks/<name>.py (the scripts are not a package)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
