"""Viewsphere coordinates, camera poses and the compass moves (docs/method.md M1.1-M1.4)."""
import math

import numpy as np
import pytest

from avlib.config import ViewsphereConfig
from avlib.geometry import (
    DIRECTIONS,
    InvalidViewpointError,
    Viewpoint,
    camera_pose,
    check_valid,
    chord_distance,
    column_bounds,
    fallback_order,
    in_bounds,
    is_valid,
    move,
    move_with_fallback,
    parse_views,
    step_arc_length,
    viewpoint_from_pose,
)

# reference table of section 1.3: from (az, polar) -> per direction N..NW (az, polar); None = invalid
MOVE_TABLE = {
    (180, 45): [(180, 25), (206.11, 33.34), (207.24, 48.36), (196.14, 60.43), (180, 65), (163.86, 60.43),
                (152.76, 48.36), (153.89, 33.34)],
    (180, 25.714): [(180, 5.714), (231.87, 17.91), (219.99, 32.15), (201.14, 42.12), (180, 45.71),
                    (158.87, 42.12), (140.01, 32.15), (128.13, 17.91)],
    (180, 75): [(180, 55), (195.97, 61.52), (200.65, 75.92), (193.99, 89.45), (180, 95), (166.0, 89.45),
                (159.35, 75.92), (164.03, 61.52)],
}


@pytest.mark.parametrize("start", list(MOVE_TABLE))
def test_moves_match_reference_table(start):
    polar = 180 / 7 if start[1] == 25.714 else start[1]
    vp = Viewpoint(start[0], polar)
    for d, (az, pol) in enumerate(MOVE_TABLE[start]):
        got = move(vp, d)
        # the table is rounded to 2 decimals: agreement within 0.01 deg (plus half a unit of rounding)
        assert abs(got.azimuth - az) <= 0.01 + 0.005, (DIRECTIONS[d], got, az)
        assert abs(got.polar - pol) <= 0.01 + 0.005, (DIRECTIONS[d], got, pol)


def test_every_move_is_a_20_degree_great_circle_arc():
    rng = np.random.default_rng(0)
    for _ in range(200):
        vp = Viewpoint(rng.uniform(0, 360), rng.uniform(0, 85))
        for d in range(8):
            a = camera_pose(vp)[:3, 3] - np.array(ViewsphereConfig().centre)
            b = camera_pose(move(vp, d))[:3, 3] - np.array(ViewsphereConfig().centre)
            ang = math.degrees(math.acos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1)))
            assert ang == pytest.approx(20.0, abs=1e-6)
            assert np.linalg.norm(b) == pytest.approx(0.40, abs=1e-12)


def test_pole_moves_use_stored_azimuth():
    # from exactly the pole, direction d lands at polar 20, azimuth stored + 180 - 45 d
    vp = Viewpoint(30.0, 0.0)
    for d in range(8):
        got = move(vp, d)
        assert got.polar == pytest.approx(20.0, abs=1e-9)
        assert (got.azimuth - (30 + 180 - 45 * d)) % 360 == pytest.approx(0.0, abs=1e-6) or \
            (got.azimuth - (30 + 180 - 45 * d)) % 360 == pytest.approx(360.0, abs=1e-6)
    # N from polar 5.71 crosses the pole and lands at 14.29 on the other side
    got = move(Viewpoint(180, 5.714), "N")
    assert got.polar == pytest.approx(14.286, abs=1e-3)
    assert min(got.azimuth, 360 - got.azimuth) == pytest.approx(0.0, abs=1e-6)


def test_camera_pose_looks_at_centre_with_right_down_forward_axes():
    cfg = ViewsphereConfig()
    for vp in [Viewpoint(180, 45), Viewpoint(37, 80), Viewpoint(0, 0), Viewpoint(250, 10)]:
        T = camera_pose(vp, cfg)
        R = T[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
        to_centre = np.array(cfg.centre) - T[:3, 3]
        assert np.allclose(R[:, 2], to_centre / np.linalg.norm(to_centre), atol=1e-12)
        assert np.linalg.norm(to_centre) == pytest.approx(cfg.radius)
        back = viewpoint_from_pose(T, cfg)
        if vp.polar > 0:
            assert back.key(4) == vp.key(4)
    # image right = increasing azimuth (East), image down = increasing polar (South)
    T = camera_pose(Viewpoint(180, 45))
    east = camera_pose(Viewpoint(181, 45))[:3, 3] - T[:3, 3]
    south = camera_pose(Viewpoint(180, 46))[:3, 3] - T[:3, 3]
    assert east @ T[:3, 0] > 0 and abs(east @ T[:3, 1]) < 1e-4
    assert south @ T[:3, 1] > 0 and abs(south @ T[:3, 0]) < 1e-9


def test_validity_and_fallback():
    assert is_valid(Viewpoint(0, 85.0)) and not is_valid(Viewpoint(0, 85.01))
    with pytest.raises(InvalidViewpointError, match="polar angle must be <= 85"):
        check_valid(Viewpoint(10, 95))
    assert fallback_order(0) == [0, 1, 7, 2, 6, 3, 5, 4]
    assert fallback_order("SE") == [3, 4, 2, 5, 1, 6, 0, 7]
    vp = Viewpoint(180, 75)
    nxt, taken = move_with_fallback(vp, "S")  # S (95) invalid, SW (89.45) invalid, SE invalid -> W
    assert taken == DIRECTIONS.index("W")
    assert nxt.key(6) == move(vp, "W").key(6)
    for d in range(8):
        assert is_valid(move_with_fallback(vp, d)[0])


def test_effective_step_lengths():
    assert step_arc_length() == pytest.approx(0.1396, abs=1e-4)
    a = Viewpoint(180, 45)
    assert chord_distance(a, move(a, "NE")) == pytest.approx(0.1389, abs=1e-4)


def test_bad_views_and_directions_give_clear_errors():
    with pytest.raises(ValueError, match="AZIMUTH,POLAR"):
        parse_views("180;45")
    with pytest.raises(ValueError, match="no views"):
        parse_views("  ")
    with pytest.raises(InvalidViewpointError, match="outside"):
        Viewpoint(0, 190)
    with pytest.raises(ValueError, match="unknown direction"):
        move(Viewpoint(0, 45), "UP")
    assert [v.key() for v in parse_views("180,25.7; 200,45")] == [(180.0, 25.7), (200.0, 45.0)]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_column_bounds_and_in_bounds_equal_the_axis_reductions(dtype):
    rng = np.random.default_rng(3)
    for n, d in ((1, 3), (7, 2), (5000, 3)):
        P = (rng.normal(size=(n, d)) * 0.1).astype(dtype)
        P[rng.integers(n)] = P[0]  # a repeated row, and exact ties with the bounds below
        lo, hi = column_bounds(P)
        assert lo.dtype == P.dtype and np.array_equal(lo, P.min(0)) and np.array_equal(hi, P.max(0))
        lo, hi = column_bounds(P[:, :2])  # a strided view, as perception passes it
        assert np.array_equal(lo, P[:, :2].min(0)) and np.array_equal(hi, P[:, :2].max(0))
        blo, bhi = np.quantile(P, 0.2, axis=0), P[0].astype(float)  # the bound equals a coordinate: inclusive
        mask = in_bounds(P, blo, bhi)
        assert np.array_equal(mask, np.all((P >= blo) & (P <= bhi), axis=1))
    assert in_bounds(np.zeros((0, 3)), np.zeros(3), np.ones(3)).shape == (0,)


def test_column_bounds_and_in_bounds_refuse_bad_shapes():
    with pytest.raises(ValueError, match="non-empty"):
        column_bounds(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="d bounds"):
        in_bounds(np.zeros((4, 3)), np.zeros(2), np.ones(2))


def test_memoised_moves_equal_fresh_ones_and_keep_the_sign_of_zero():
    import avlib.geometry as G

    def fresh(vp, d):  # the move computed without the memo
        return G._move.__wrapped__(float(vp.azimuth), float(vp.polar), d, 20.0, 1.0, 1.0)

    rng = np.random.default_rng(2)
    for _ in range(40):
        vp = Viewpoint(180.0, 180.0 / 7)
        for _ in range(5):
            d = int(rng.integers(8))
            got = move(vp, d)
            assert got == fresh(vp, d) and move(vp, d) is got  # the second call is served by the memo
            vp = got
    # -0.0 == 0.0 but a separate memo entry: the result is the fresh move of each
    for az in (0.0, -0.0):
        got, want = move(Viewpoint(az, 30.0), 2), fresh(Viewpoint(az, 30.0), 2)
        assert (got.azimuth, got.polar) == (want.azimuth, want.polar)
    assert G._move(0.0, 30.0, 2, 20.0, 1.0, 1.0) is not G._move(-0.0, 30.0, 2, 20.0, -1.0, 1.0)
    assert move(Viewpoint(-0.0, 30.0), 2) is not move(Viewpoint(0.0, 30.0), 2)  # move passes the signs on
    assert move(Viewpoint(10.0, -0.0), 2) is not move(Viewpoint(10.0, 0.0), 2)


def test_cross_gives_the_bits_of_np_cross():
    """geometry.cross is np.cross (broadcast rows, single vectors and a constant axis), bit for bit, also for
    signed zeros, inf, NaN, subnormal and huge entries."""
    from avlib.geometry import E_Z, cross

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(4000, 3)), rng.normal(size=(4000, 3))
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e-310, 1e308, -1.0])
    a[:1000], b[:1000] = rng.choice(special, (1000, 3)), rng.choice(special, (1000, 3))
    with np.errstate(all="ignore"):
        pairs = [(a, b), (a, E_Z), (a[:5], b[7])] + [(a[i], b[i]) for i in range(0, 4000, 7)] + \
            [(a[i], [0, 0, 1]) for i in range(0, 1000, 3)]
        pairs += [(a.astype(np.float32), b.astype(np.float32)), (a[:9].astype(int), b[:9].astype(int) * 0 + 2),
                  (a[:9].astype(np.float32), E_Z)]
        for x, y in pairs:
            want, got = np.cross(x, y), cross(x, y)
            assert got.shape == want.shape and got.dtype == want.dtype and got.tobytes() == want.tobytes()


def test_moves_all_valid_only_when_every_move_is():
    """moves_all_valid(vp) says True only for viewpoints whose 8 moves are all valid (a move changes the polar
    angle by at most its arc), and it is True up to the limit minus the step."""
    from avlib.geometry import moves_all_valid

    cfg = ViewsphereConfig()
    rng = np.random.default_rng(4)
    n_true = 0
    for az, pol in zip(rng.uniform(0, 360, 3000), rng.uniform(0, cfg.max_polar_deg, 3000)):
        vp = Viewpoint(float(az), float(pol))
        every = all(is_valid(move(vp, d, cfg.step_deg), cfg) for d in range(8))
        if moves_all_valid(vp, cfg.step_deg, cfg):
            n_true += 1
            assert every, vp
    assert 0 < n_true < 3000
    for step in (-20.0, 35.0):  # a negative step is an arc of the same length
        for pol in (40.0, 49.0, 60.0, 64.0, 70.0):
            vp = Viewpoint(180.0, pol)
            if moves_all_valid(vp, step, cfg):
                assert all(is_valid(move(vp, d, step), cfg) for d in range(8)), (step, pol)
    assert not moves_all_valid(Viewpoint(180.0, 70.0), -20.0, cfg)
    # the bound is tight: straight south from just inside the limit lands just inside it
    edge = Viewpoint(10.0, cfg.max_polar_deg - cfg.step_deg - 1e-5)
    assert moves_all_valid(edge, cfg.step_deg, cfg)
    assert max(move(edge, d, cfg.step_deg).polar for d in range(8)) > cfg.max_polar_deg - 1e-4
