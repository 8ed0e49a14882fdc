"""Shared pytest configuration for the avlib test suite."""

from __future__ import annotations

import os

# Headless plotting: must be set before anything imports matplotlib.pyplot.
os.environ.setdefault("MPLBACKEND", "Agg")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

try:  # hypothesis: no per-example deadline (CI machines are slow and shared)
    from hypothesis import settings as _hyp_settings

    _hyp_settings.register_profile("avlib", deadline=None, print_blob=True)
    _hyp_settings.register_profile("ci", deadline=None, print_blob=True, derandomize=True)
    _hyp_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "avlib"))
except ImportError:  # pragma: no cover - hypothesis is a dev requirement
    pass


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: a slower test (seconds, not milliseconds)")


@pytest.fixture(scope="session")
def ycb_root() -> Path:
    """The YCB root from AVLIB_YCB_ROOT (layout <id>/google_16k/textured.obj); skip when unavailable."""
    value = os.environ.get("AVLIB_YCB_ROOT", "").strip()
    if not value:
        pytest.skip("AVLIB_YCB_ROOT is not set: YCB-based test skipped (make test sets it to ../shared/ycb)")
    root = Path(value).expanduser()
    if not root.is_dir():
        pytest.skip(f"AVLIB_YCB_ROOT={value} does not exist: YCB-based test skipped")
    return root.resolve()
