"""The owner of one pybullet client, shared by the scene, the physics trial and the reachability check.

Importing this module imports pybullet with its "pybullet build time: ..." banner silenced (the banner is
printed by pybullet's C code on stderr; every command and worker process would print it otherwise).
"""
from __future__ import annotations

import os
import sys


def import_pybullet_quietly():
    """`import pybullet` with file descriptor 2 pointed at /dev/null for the duration (the build-time banner);
    a no-op when pybullet is imported already. Import errors propagate unchanged."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    try:
        sys.stderr.flush()
        saved, null = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    except OSError:  # no usable stderr descriptor: import as is
        import pybullet
        return pybullet
    try:
        os.dup2(null, 2)
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)
    return pybullet


try:
    import_pybullet_quietly()
except ImportError:  # reported where pybullet is used
    pass


class PybulletOwner:
    """Owns one pybullet client (`self._pb`, `self.client`, `self._closed`); a context manager."""

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        if not getattr(self, "_closed", True):
            try:
                self._pb.disconnect(physicsClientId=self.client)
            except Exception:
                pass
            self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()
