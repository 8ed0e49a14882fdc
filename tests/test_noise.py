"""Tests for avlib.sim.noise: statistics are seeded; every tolerance is justified by its sample size."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import zoom
from scipy.stats import norm

from avlib.config import CameraConfig, NoiseConfig
from avlib.sim.noise import MODELS, apply_noise, depth_edges, incidence_angles, surface_normals

CAM = CameraConfig()
K = CAM.K
H, W = CAM.height, CAM.width
ALL = ("gaussian", "dexnet", "grazing")


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def rays(h: int = H, w: int = W) -> tuple[np.ndarray, np.ndarray]:
    """x = (u - cx) / fx as (1, w), y = (v - cy) / fy as (h, 1)."""
    return ((np.arange(w) - CAM.cx) / CAM.fx)[None, :], ((np.arange(h) - CAM.cy) / CAM.fy)[:, None]


def plane(n: np.ndarray, d: float = 1.0, near: float = CAM.near, far: float = CAM.far):
    """Analytic depth of the plane through (0, 0, d) with normal n (camera frame), NaN outside (near, far),
    and the exact incidence angle (deg) between n and each pixel's viewing ray."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    x, y = rays()
    nr = n[0] * x + n[1] * y + n[2]  # n . r, r = (x, y, 1)
    with np.errstate(divide="ignore"):
        z = n[2] * d / nr  # n . (z r) = n . (0, 0, d)
    z = np.where((z > near) & (z < far), z, np.nan)
    angle = np.degrees(np.arccos(np.abs(nr) / np.sqrt(x * x + y * y + 1)))
    return z, angle


def tilt_x(deg: float) -> np.ndarray:
    """Normal of a plane tilted by deg about the camera x-axis (top of the image farther away)."""
    t = np.radians(deg)
    return np.array([0.0, -np.sin(t), np.cos(t)])


def tilt_y(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([-np.sin(t), 0.0, np.cos(t)])


def edge_mask(z: np.ndarray, jump: float = 0.02) -> np.ndarray:
    """Independent reference: valid pixels with a 4-neighbour NaN or > jump away in depth."""
    zp = np.pad(z, 1, constant_values=np.nan)
    c = zp[1:-1, 1:-1]
    e = np.zeros(z.shape, bool)
    for nb, inside in (
        (zp[:-2, 1:-1], np.arange(z.shape[0])[:, None] > 0),
        (zp[2:, 1:-1], np.arange(z.shape[0])[:, None] < z.shape[0] - 1),
        (zp[1:-1, :-2], np.arange(z.shape[1])[None, :] > 0),
        (zp[1:-1, 2:], np.arange(z.shape[1])[None, :] < z.shape[1] - 1),
    ):
        with np.errstate(invalid="ignore"):
            e |= inside & ~(np.abs(nb - c) <= jump)
    return e & ~np.isnan(z)


# ----------------------------------------------------------------------------- general contract

def test_no_models_returns_equal_copy():
    d = np.full((H, W), 0.7, np.float32)
    d[10:20, 30:40] = np.nan
    for cfg in (NoiseConfig(), NoiseConfig(models=("none",))):
        out = apply_noise(d, K, cfg, rng())
        assert out is not d and not np.shares_memory(out, d)
        assert out.dtype == d.dtype
        assert np.array_equal(out, d, equal_nan=True)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_input_untouched_dtype_kept_nan_kept(dtype):
    d = np.full((H, W), 0.6, dtype)
    d[100:150, 200:260] = np.nan
    before = d.copy()
    out = apply_noise(d, K, NoiseConfig(models=ALL), rng())
    assert np.array_equal(d, before, equal_nan=True)
    assert out.dtype == dtype and out.shape == d.shape
    assert np.isnan(out[np.isnan(d)]).all()


def test_same_seed_same_output_different_seed_different():
    z, _ = plane(tilt_x(75.0))
    cfg = NoiseConfig(models=ALL)
    a, b, c = (apply_noise(z, K, cfg, rng(s)) for s in (3, 3, 4))
    assert np.array_equal(a, b, equal_nan=True)
    assert not np.array_equal(a, c, equal_nan=True)
    assert not np.array_equal(np.isnan(a), np.isnan(c))  # the dropout pattern differs too


def test_models_applied_in_fixed_order_whatever_the_tuple_order():
    z, _ = plane(tilt_x(75.0))
    a = apply_noise(z, K, NoiseConfig(models=("grazing", "dexnet", "gaussian")), rng(5))
    b = apply_noise(z, K, NoiseConfig(models=("gaussian", "dexnet", "grazing")), rng(5))
    assert np.array_equal(a, b, equal_nan=True)


# ----------------------------------------------------------------------------- gaussian

def test_gaussian_is_clipped_normal_with_depth_proportional_sigma():
    d = np.full((H, W), 0.5)
    out = apply_noise(d, K, NoiseConfig(models=("gaussian",), gaussian_percent=1.0), rng(1))
    sigma = 0.5 * 1.0 / 100
    noise = (out - d).ravel()
    # clipping (not resampling) N(0,1) to [-1, 1]: E[X^2] = (2Phi(1) - 1 - 2phi(1)) + 2(1 - Phi(1)) = 1 - 2phi(1)
    std_clipped = np.sqrt(1 - 2 * norm.pdf(1.0))  # 0.7184 (truncated-and-resampled would be 0.5396)
    # relative s.e. of a sample std is sqrt((kurtosis - 1) / 4n) <= sqrt(2 / 4n) = 0.13% -> 1% is > 7 s.e.
    assert noise.std() == pytest.approx(std_clipped * sigma, rel=0.01)
    assert np.abs(noise).max() <= sigma * (1 + 1e-9)
    # s.e. of the mean: 0.72 sigma / sqrt(n) = 6.5e-6 m -> 3e-5 m is 4.6 s.e.
    assert abs(noise.mean()) < 3e-5
    # mass piled at +-sigma: P(|X| >= 1) = 2(1 - Phi(1)) = 0.3173; s.e. sqrt(p(1-p)/n) = 0.00084
    at_clip = np.mean(np.abs(noise) >= sigma * (1 - 1e-9))
    assert at_clip == pytest.approx(2 * (1 - norm.cdf(1.0)), abs=0.005)


def test_gaussian_sigma_scales_with_depth_and_keeps_nan():
    d = np.full((H, W), 0.5)
    d[:, W // 2:] = 2.0
    d[200:210, :] = np.nan
    out = apply_noise(d, K, NoiseConfig(models=("gaussian",), gaussian_percent=2.0), rng(2))
    assert np.array_equal(np.isnan(out), np.isnan(d))
    near, far = (out - d)[:, : W // 2], (out - d)[:, W // 2:]
    # each half has ~150k samples: relative s.e. of each std <= 0.19%, of the ratio <= 0.27% -> 2% is > 7 s.e.
    assert np.nanstd(far) / np.nanstd(near) == pytest.approx(4.0, rel=0.02)
    assert np.nanmax(np.abs(far)) <= 2.0 * 0.02 * (1 + 1e-9)


# ----------------------------------------------------------------------------- dexnet

def test_dexnet_is_one_gamma_per_image_plus_bicubic_zoomed_grid():
    d = np.full((H, W), 0.5)
    d[50:60, 70:90] = np.nan
    cfg = NoiseConfig(models=("dexnet",))
    out = apply_noise(d, K, cfg, rng(7))
    ref = rng(7)  # replay the documented draws: one gamma, then the (H/r, W/r) grid
    g = ref.gamma(cfg.gamma_shape, 1.0 / cfg.gamma_shape)
    grid = ref.normal(0.0, cfg.gp_sigma, (H // cfg.gp_rescale, W // cfg.gp_rescale))
    expected = d * g + zoom(grid, (H / grid.shape[0], W / grid.shape[1]), order=3)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
    assert np.array_equal(np.isnan(out), np.isnan(d))


def test_dexnet_gamma_has_mean_one_and_spread_one_over_sqrt_k():
    d = np.full((48, 64), 0.5)
    cfg = NoiseConfig(models=("dexnet",), gp_sigma=0.0)
    ratios = []
    for seed in range(2000):
        r = apply_noise(d, K, cfg, rng(seed)) / d
        assert np.ptp(r) < 1e-12  # a single multiplicative factor for the whole image
        ratios.append(r[0, 0])
    ratios = np.array(ratios)
    sd = 1 / np.sqrt(cfg.gamma_shape)  # Gamma(k, 1/k): mean 1, std 1/sqrt(k) = 0.0316
    # s.e. of the mean over 2000 images: 0.0316 / sqrt(2000) = 7.1e-4 -> 3e-3 is 4.2 s.e.
    assert abs(ratios.mean() - 1) < 3e-3
    # relative s.e. of the std: ~1 / sqrt(2 * 2000) = 1.6% -> 8% is 5 s.e.
    assert ratios.std() == pytest.approx(sd, rel=0.08)


def test_dexnet_mean_ratio_is_one_with_default_field():
    d = np.full((48, 64), 0.5)
    cfg = NoiseConfig(models=("dexnet",))
    means = np.array([np.mean(apply_noise(d, K, cfg, rng(s)) / d) for s in range(500)])
    # dominated by the gamma factor: s.e. 0.0316 / sqrt(500) = 1.4e-3 -> 6e-3 is 4.2 s.e.
    assert abs(means.mean() - 1) < 6e-3


def test_dexnet_field_is_spatially_correlated():
    d = np.full((H, W), 0.5)
    cfg = NoiseConfig(models=("dexnet",))
    out = apply_noise(d, K, cfg, rng(11))
    # on a plane g * z is constant, so the spatial spread of out is the field alone
    field_std = out.std()
    # bicubic interpolation of N(0, s) nodes: s at the nodes, less in between (~0.87 s over the image,
    # averaged over 4800 independent nodes, so the image-to-image spread is ~1%)
    assert 0.75 * cfg.gp_sigma < field_std < 1.0 * cfg.gp_sigma
    # white noise would give neighbour differences of sqrt(2) * std; a field smooth over 8 px gives ~0.2 std
    assert np.diff(out, axis=1).std() < 0.35 * field_std
    assert np.diff(out, axis=0).std() < 0.35 * field_std


# ----------------------------------------------------------------------------- geometry

@pytest.mark.parametrize("normal", [tilt_x(30.0), tilt_x(60.0), tilt_y(45.0), tilt_x(80.0)])
def test_incidence_angles_of_tilted_planes(normal):
    z, angle = plane(normal)
    got = incidence_angles(z, K)
    interior = ~np.isnan(z) & ~edge_mask(z)
    assert interior.sum() > 0.4 * z.size
    assert np.isnan(got[~interior]).all()  # NaN depth, NaN neighbours: undefined
    # central differences of points lying exactly on a plane give its exact normal: only rounding error,
    # far inside the required 0.5 deg
    assert np.abs(got[interior] - angle[interior]).max() < 1e-6
    got32 = incidence_angles(z.astype(np.float32), K)
    assert got32.dtype == np.float32
    assert np.nanmax(np.abs(got32[interior] - angle[interior])) < 0.05
    # the viewing ray through the principal point meets the plane at the tilt angle
    tilt = np.degrees(np.arccos(abs(normal[2]) / np.linalg.norm(normal)))
    centre = got[int(CAM.cy) : int(CAM.cy) + 2, int(CAM.cx) : int(CAM.cx) + 2]
    assert np.mean(centre) == pytest.approx(tilt, abs=0.1)


def test_surface_normals_of_tilted_plane_face_the_camera():
    normal = tilt_x(50.0)
    z, _ = plane(normal)
    n = surface_normals(z, K)
    interior = ~np.isnan(z) & ~edge_mask(z)
    np.testing.assert_allclose(n[interior], np.broadcast_to(-normal, n.shape)[interior], atol=1e-9)
    assert np.isnan(n[~interior]).all()
    np.testing.assert_allclose(incidence_angles(z, K, normals=n)[interior], incidence_angles(z, K)[interior], atol=1e-9)


def test_depth_edges_matches_reference_definition():
    z = np.full((60, 80), 1.0)
    z[20:40, 30:50] = 0.9  # 10 cm step: edge on both sides
    z[5:8, 5:8] = 1.015  # 1.5 cm bump: not an edge
    z[50, 60] = np.nan
    e = depth_edges(z)
    assert np.array_equal(e, edge_mask(z))
    assert e.sum() == 76 + 80 + 4  # inner ring of the 20x20 step, outer ring (no corners), 4 around the hole
    assert not e[5:8, 5:8].any()


# ----------------------------------------------------------------------------- grazing

def test_grazing_keeps_every_pixel_of_a_fronto_parallel_plane():
    d = np.full((H, W), 0.8)
    cfg = NoiseConfig(models=("grazing",))
    # off-axis viewing angles reach atan(400 px / 554 px) = 36 deg at the corners, well below 70
    assert np.nanmax(incidence_angles(d, K)) < 37.0
    for seed in range(3):
        assert not np.isnan(apply_noise(d, K, cfg, rng(seed))).any()  # border pixels included


def test_grazing_angles_come_from_the_clean_depth():
    # 1% gaussian noise on a 1.4 mm pixel footprint would fake ~75 deg normals; the dropout must not see it
    d = np.full((H, W), 0.8)
    out = apply_noise(d, K, NoiseConfig(models=("gaussian", "grazing")), rng(0))
    assert not np.isnan(out).any()


def test_grazing_drop_rate_on_plane_tilted_80_deg_matches_ramp():
    z, angle = plane(tilt_x(80.0))  # valid rows (z < 3 m) see the plane at 57 .. 84 deg
    cfg = NoiseConfig(models=("grazing",), grazing_deg=70.0)
    interior = ~np.isnan(z) & ~edge_mask(z)
    p = np.clip((angle - 70.0) / 20.0, 0, 1)
    dropped = np.stack([np.isnan(apply_noise(z, K, cfg, rng(s))) for s in range(4)])
    assert dropped[:, ~np.isnan(z) & edge_mask(z)].all()  # silhouette / NaN-border pixels: p = 1
    assert not dropped[:, interior & (p == 0)].any()  # below 70 deg nothing is lost
    n_int = interior.sum() * 4  # ~ 4 x 195k Bernoulli trials
    se = np.sqrt(np.sum(p[interior] * (1 - p[interior])) * 4) / n_int
    assert 0.1 < p[interior].mean() < 0.5  # the test is not trivial (~0.17)
    assert abs(dropped[:, interior].mean() - p[interior].mean()) < max(5 * se, 0.005)
    # the ramp itself, per 2-degree bin of the exact angle (each bin holds > 5k trials -> s.e. < 0.7%)
    for lo in range(70, 84, 2):
        sel = interior & (angle >= lo) & (angle < lo + 2)
        assert sel.sum() * 4 > 5000
        assert dropped[:, sel].mean() == pytest.approx(p[sel].mean(), abs=0.035)


def test_grazing_drops_both_sides_of_a_depth_step_and_nan_neighbours_only():
    d = np.full((H, W), 1.0)
    d[100:200, 250:400] = 0.6  # box face in front of a wall: 40 cm jump
    d[300:320, 100:120] = np.nan  # hole
    d[400:420, 500:520] = 1.01  # 1 cm step: not a discontinuity, but steep to central differences
    out = apply_noise(d, K, NoiseConfig(models=("grazing",)), rng(9))
    expected_lost = np.isnan(d) | edge_mask(d)  # all other pixels are seen at < 37 deg (p = 0)
    assert expected_lost[99, 300] and expected_lost[100, 300]  # wall pixel and box pixel at the step
    # the 1-pixel band either side of the 1 cm step: 1 cm over a 3.6 mm baseline -> ~74 deg -> p ~ 0.2
    band = np.zeros(d.shape, bool)
    band[399:421, 499:521] = True
    band[401:419, 501:519] = False
    assert not expected_lost[band].any()
    assert np.array_equal(np.isnan(out)[~band], expected_lost[~band])
    assert 0.05 < np.isnan(out)[band].mean() < 0.5  # partial loss there (~160 pixels)


def test_grazing_uses_given_normals():
    z, _ = plane(tilt_x(80.0))
    interior = ~np.isnan(z) & ~edge_mask(z)
    cfg = NoiseConfig(models=("grazing",))
    facing = np.broadcast_to(np.array([0.0, 0.0, -1.0]), z.shape + (3,))  # pretend fronto-parallel
    out = apply_noise(z, K, cfg, rng(0), normals=facing)
    assert not np.isnan(out[interior]).any()
    assert np.isnan(out[~interior]).all()  # discontinuities are dropped whatever the normals
    exact = np.broadcast_to(tilt_x(80.0), z.shape + (3,))
    a = apply_noise(z, K, cfg, rng(0), normals=exact)
    b = apply_noise(z, K, cfg, rng(0))
    assert np.mean(np.isnan(a) != np.isnan(b)) < 1e-3  # same geometry, same draws
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        apply_noise(z, K, cfg, rng(0), normals=np.zeros((H, W)))


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize(
    "depth, k, match",
    [
        (np.ones(100), K, "2-D"),
        (np.ones((4, 5, 1)), K, "2-D"),
        (np.ones((4, 5), np.uint16), K, "float32/float64"),
        (np.full((4, 5), np.inf), K, "NaN"),
        (np.ones((4, 5)), np.eye(3)[:2], "3x3"),
        (np.ones((4, 5)), np.eye(4), "3x3"),
        (np.ones((4, 5)), np.diag([-1.0, 1.0, 1.0]), "fx > 0"),
    ],
)
def test_bad_shapes_and_types_raise(depth, k, match):
    with pytest.raises(ValueError, match=match):
        apply_noise(depth, k, NoiseConfig(models=("gaussian",)), rng())
    if depth.ndim != 2 or k.shape != (3, 3):
        with pytest.raises(ValueError, match=match):
            incidence_angles(depth, k)


def test_bad_config_raises():
    d = np.ones((8, 8))
    with pytest.raises(ValueError, match="valid models are") as e:
        apply_noise(d, K, NoiseConfig(models=("gaussian", "perlin")), rng())
    assert all(m in str(e.value) for m in MODELS) and "perlin" in str(e.value)
    with pytest.raises(ValueError, match=r"models=\('gaussian',\)"):
        apply_noise(d, K, NoiseConfig(models="gaussian"), rng())
    for bad in (dict(grazing_deg=90.0), dict(gamma_shape=0.0), dict(gp_rescale=0), dict(gaussian_percent=-1)):
        with pytest.raises(ValueError):
            apply_noise(d, K, NoiseConfig(models=ALL, **bad), rng())
    with pytest.raises(ValueError, match="Generator"):
        apply_noise(d, K, NoiseConfig(models=ALL), 0)
