"""The owner of one pybullet client, shared by the scene, the physics trial and the reachability check."""
from __future__ import annotations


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
