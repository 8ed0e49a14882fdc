"""Lazy public names for avlib's subpackages.

`from avlib.sim import Scene` works as if avlib/sim/__init__.py imported it, but the submodule is imported only
when the name is first used, so importing one light module (avlib.sim.objects for an object id, avlib.study.presets
for a preset) does not import pybullet, open3d or the whole study layer, and `python -m avlib --help` stays fast.
"""
from __future__ import annotations

import importlib
import sys
from typing import Any, Callable


def lazy_exports(package: str, exports: dict[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """(__getattr__, __dir__) for `package` whose public names map to the submodules that define them:
    exports = {"Scene": "scene", ...} means avlib.<package>.scene.Scene. The first access imports the submodule
    and binds the name in the package; an unknown name raises AttributeError (so `from package import submodule`
    still imports the submodule)."""

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *exports})

    return __getattr__, __dir__
