"""benchmarks/ssl_pieces.py: its fixed inputs and the digests it compares runs by."""
from __future__ import annotations

import numpy as np
import pytest
from _benchmarks import load_benchmark


@pytest.fixture(scope="module")
def sp():
    return load_benchmark("ssl_pieces")


def test_viewpoints_are_the_start_and_its_valid_one_and_two_step_moves(sp):
    from avlib.config import paper
    from avlib.geometry import Viewpoint, chord_distance, is_valid

    vcfg = paper().viewsphere
    vps = sp.viewpoints()
    assert vps[0].key() == Viewpoint(*vcfg.start).key()
    assert all(is_valid(v, vcfg) for v in vps)
    assert len(vps) == 1 + 8 + 64  # from 25.7 deg polar, two 20 deg moves stay below the 85 deg limit
    # every viewpoint lies at most two 20 deg arcs from the start (a chord of 2 r sin(20 deg) per move)
    r = 0.40
    assert max(chord_distance(vps[0], v, r) for v in vps) <= 2 * 2 * r * np.sin(np.radians(10.0)) + 1e-9


def test_views_render_and_perceive_the_same_bits_twice(sp, monkeypatch):
    """The digests `--against` compares are those of deterministic outputs: two runs of the same code agree on
    every view, and a changed depth image changes its digest."""
    monkeypatch.setattr(sp, "SCENES", sp.SCENES[:1])
    monkeypatch.setattr(sp, "viewpoints", lambda real=sp.viewpoints: real()[:6])
    r1, p1, d1 = sp.time_views(1)
    r2, p2, d2 = sp.time_views(1)
    assert d1 == d2 and len(d1) == 6 and len(set(d1)) == 6
    assert all(t > 0 for t in r1 + p1)
    depth = np.ones((4, 4), np.float32)
    other = depth.copy()
    other[2, 2] = np.nextafter(np.float32(1), np.float32(2))
    assert sp.digest(depth, (1, 2)) != sp.digest(other, (1, 2)) and sp.digest(depth, (1, 2)) == sp.digest(depth, (1, 2))
