"""Optional compiled kernels (numba) for the per-pixel passes of the renderer and of perception.

A kernel fuses several numpy passes over an image into one loop that does the same IEEE operations in the same
order on each element (no fast-math: no reassociation, no fused multiply-add), so its output is bit for bit what the
numpy code gives; tests/test_kernels.py checks that on real views and on edge cases. The exceptions are named in
their modules' docstrings (e.g. the table plane's fit, avlib.perception.kernels.plane_fit: the centred normal
equations, not lstsq). numba is a dependency
(environment.txt); without it, or with AVLIB_NUMBA=0, `njit` returns None and the callers take their numpy path.
Compiled code is cached on disk (numba's cache: __pycache__ beside the module, else a user cache folder).
"""
from __future__ import annotations

import os
from typing import Callable, TypeVar

F = TypeVar("F", bound=Callable)

DISABLE_ENV = "AVLIB_NUMBA"


def enabled() -> bool:
    """True when numba is importable and AVLIB_NUMBA is not 0 (read once per kernel, at its definition)."""
    if os.environ.get(DISABLE_ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def njit(fn: F) -> F | None:
    """`fn` compiled with numba (IEEE semantics, errors as numpy: x/0 gives inf or NaN, never raises), or None
    when kernels are disabled. Compilation happens on the first call (a few seconds, then cached on disk)."""
    if not enabled():
        return None
    import numba

    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
