"""Optional depth-image noise models (all off by default, as in the paper's simulation).

Frame: camera optical frame (x right, y down, z forward). Depth images are (H, W) metric z-depth in
metres, NaN = no measurement; pixel (u, v) = (column, row) has its centre at integer coordinates.
Angles are in degrees. Models (NoiseConfig.models), always applied in this order when present:

* "gaussian": z += n, n ~ N(0, sigma = z * gaussian_percent / 100) clipped to [-sigma, sigma]
  (clipped, not resampled: exactly the original ROS callback's std::min / std::max).
* "dexnet": Dex-Net 2.0 (Mahler et al. 2017): z *= g, one g ~ Gamma(k, 1/k) per image (mean 1),
  plus a smooth Gaussian field: an (H // r, W // r) grid of N(0, gp_sigma) values upsampled
  bicubically (scipy.ndimage.zoom, order 3) to (H, W).
* "grazing": pixels whose surface normal makes an angle > grazing_deg with the viewing ray are set to
  NaN with probability rising linearly from 0 at grazing_deg to 1 at 90 deg; pixels at depth
  discontinuities (a 4-neighbour NaN or > EDGE_JUMP_M away in depth) are always dropped.
  The geometry (normals, discontinuities) comes from the depth image passed to `apply_noise`,
  i.e. the clean surface, so the other models' noise does not fake grazing angles.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.ndimage import zoom

from avlib.config import NoiseConfig

MODELS: tuple[str, ...] = ("gaussian", "dexnet", "grazing")
"""Valid model names, in the order they are applied ("none" is also accepted and ignored)."""

EDGE_JUMP_M: float = 0.02
"""Depth difference to a 4-neighbour (m) above which a pixel counts as a silhouette edge."""


# ----------------------------------------------------------------------------- validation

def _check_depth(depth: np.ndarray, min_size: int = 1) -> np.ndarray:
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(
            f"depth must be a 2-D (H, W) image of z-depth in metres, got shape {depth.shape}; "
            "reshape it to (height, width)"
        )
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(
            f"depth must be float32/float64 metres with NaN for no measurement, got dtype {depth.dtype}; "
            "convert e.g. uint16 millimetres with depth.astype(np.float32) / 1000 and set zeros to NaN"
        )
    if min(depth.shape) < min_size:
        raise ValueError(f"depth image {depth.shape} is too small: need at least {min_size}x{min_size} pixels")
    if np.isinf(depth).any():
        raise ValueError("depth contains +-inf; mark pixels without a measurement with NaN instead")
    return depth


def _check_K(K: np.ndarray) -> tuple[float, float, float, float]:
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(
            f"K must be the 3x3 pinhole intrinsic matrix [[fx,0,cx],[0,fy,cy],[0,0,1]], got shape {K.shape}; "
            "use CameraConfig.K"
        )
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not (np.isfinite(K).all() and fx > 0 and fy > 0):
        raise ValueError(f"K must be finite with fx > 0 and fy > 0, got fx={fx}, fy={fy}")
    return float(fx), float(fy), float(cx), float(cy)


def _check_cfg(cfg: NoiseConfig) -> tuple[str, ...]:
    models = cfg.models
    if isinstance(models, str):
        raise ValueError(f"NoiseConfig.models must be a tuple of model names; write models=({models!r},)")
    if not isinstance(models, (tuple, list)):
        raise ValueError(f"NoiseConfig.models must be a tuple of model names from {list(MODELS)}, got {models!r}")
    unknown = [m for m in models if m not in MODELS and m != "none"]
    if unknown:
        raise ValueError(f"unknown noise model(s) {unknown}; valid models are {list(MODELS)} (or 'none')")
    if "gaussian" in models and not (np.isfinite(cfg.gaussian_percent) and 0 <= cfg.gaussian_percent <= 100):
        raise ValueError(f"gaussian_percent must be in [0, 100] (percent of depth), got {cfg.gaussian_percent}")
    if "dexnet" in models:
        if not (np.isfinite(cfg.gamma_shape) and cfg.gamma_shape > 0):
            raise ValueError(f"gamma_shape must be > 0 (Dex-Net uses 1000), got {cfg.gamma_shape}")
        if not (np.isfinite(cfg.gp_sigma) and cfg.gp_sigma >= 0):
            raise ValueError(f"gp_sigma must be >= 0 metres, got {cfg.gp_sigma}")
        if int(cfg.gp_rescale) != cfg.gp_rescale or cfg.gp_rescale < 1:
            raise ValueError(f"gp_rescale must be a positive integer number of pixels, got {cfg.gp_rescale}")
    if "grazing" in models and not (np.isfinite(cfg.grazing_deg) and 0 <= cfg.grazing_deg < 90):
        raise ValueError(f"grazing_deg must be in [0, 90) degrees, got {cfg.grazing_deg}")
    return tuple(m for m in MODELS if m in models)


# ----------------------------------------------------------------------------- geometry

def _rays(shape: tuple[int, int], fx: float, fy: float, cx: float, cy: float, dtype=np.float64):
    """Per-column x = (u - cx) / fx (1, W) and per-row y = (v - cy) / fy (H, 1): ray r = (x, y, 1), P = z r."""
    H, W = shape
    x = ((np.arange(W) - cx) / fx).astype(dtype)[None, :]
    y = ((np.arange(H) - cy) / fy).astype(dtype)[:, None]
    return x, y


def depth_edges(depth: np.ndarray, max_jump: float = EDGE_JUMP_M) -> np.ndarray:
    """(H, W) bool: valid pixels with a 4-neighbour that is NaN or differs in depth by > max_jump metres."""
    z = _check_depth(depth)
    edge = np.zeros(z.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        bad_v = ~(np.abs(z[1:] - z[:-1]) <= max_jump)  # NaN compares False -> bad
        bad_u = ~(np.abs(z[:, 1:] - z[:, :-1]) <= max_jump)
    edge[1:] |= bad_v
    edge[:-1] |= bad_v
    edge[:, 1:] |= bad_u
    edge[:, :-1] |= bad_u
    edge &= ~np.isnan(z)
    return edge


def _normal_terms(z: np.ndarray, fx: float, fy: float, cx: float, cy: float):
    """Closed form of n = Tu x Tv for the central-difference tangents of the back-projected points.

    With dU = z[u+1] - z[u-1], sU = z[u+1] + z[u-1] (along u), dV, sV likewise along v and ray
    r = (x, y, 1) (P = z r): Tu = (x dU + sU / fx, y dU, dU), Tv = (x dV, y dV + sV / fy, dV), so
    fx fy (Tu x Tv) = (nx, ny, -t) with nx = fx dU sV, ny = fy dV sU, t = x nx + y ny + sU sV,
    and n . r = -sU sV. Returns (nx, ny, t, sU sV); NaN where a neighbour is NaN. At the image border the
    missing neighbour is extrapolated linearly in inverse depth, which is exact for planes (1/z is affine
    in (u, v) on a plane), so border pixels get proper normals.
    """
    H, W = z.shape
    zp = np.empty((H + 2, W + 2), dtype=z.dtype)
    zp[1:-1, 1:-1] = z
    with np.errstate(divide="ignore", invalid="ignore"):
        zp[1:-1, 0] = 1 / (2 / z[:, 0] - 1 / z[:, 1])
        zp[1:-1, -1] = 1 / (2 / z[:, -1] - 1 / z[:, -2])
        zp[0, 1:-1] = 1 / (2 / z[0] - 1 / z[1])
        zp[-1, 1:-1] = 1 / (2 / z[-1] - 1 / z[-2])
    left, right = zp[1:-1, :-2], zp[1:-1, 2:]
    up, down = zp[:-2, 1:-1], zp[2:, 1:-1]
    x, y = _rays(z.shape, fx, fy, cx, cy, z.dtype)
    sU = right + left
    sV = down + up
    nx = np.subtract(right, left)
    nx *= sV
    nx *= z.dtype.type(fx)
    ny = np.subtract(down, up)
    ny *= sU
    ny *= z.dtype.type(fy)
    sUsV = np.multiply(sU, sV, out=sU)
    t = np.multiply(nx, x, out=sV)
    t += ny * y
    t += sUsV
    return nx, ny, t, sUsV


def _incidence_cos(z: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """cos(incidence angle) from depth-estimated normals; NaN where z or a 4-neighbour is NaN."""
    nx, ny, t, sUsV = _normal_terms(z, fx, fy, cx, cy)
    x, y = _rays(z.shape, fx, fy, cx, cy, z.dtype)
    with np.errstate(invalid="ignore", divide="ignore"):
        n2 = np.multiply(nx, nx, out=nx)
        n2 += np.multiply(ny, ny, out=ny)
        n2 += np.multiply(t, t, out=t)
        n2 *= x * x + y * y + 1  # |n|^2 |r|^2
        np.sqrt(n2, out=n2)
        cos = np.abs(sUsV, out=sUsV)
        cos /= n2
    cos[np.isnan(z)] = np.nan
    return cos


def surface_normals(depth: np.ndarray, K: np.ndarray, max_jump: float = EDGE_JUMP_M) -> np.ndarray:
    """(H, W, 3) unit surface normals in the camera frame, facing the camera, from a depth image (m).

    Normal = cross product of the central-difference tangents along u and v of the back-projected points
    X = (u - cx) z / fx, Y = (v - cy) z / fy, Z = z. NaN where the depth or a 4-neighbour is NaN, or at a
    depth jump > max_jump metres to a 4-neighbour (silhouette edges, where the normal is undefined).
    """
    z = _check_depth(depth, min_size=2).astype(np.float64)
    nx, ny, t, sUsV = _normal_terms(z, *_check_K(K))
    with np.errstate(invalid="ignore", divide="ignore"):
        # (nx, ny, -t) . P = -z sU sV, so multiplying by sign(z sU sV) makes the normal face the camera
        scale = np.sign(sUsV * z) / np.sqrt(nx * nx + ny * ny + t * t)
    out = np.stack((nx * scale, ny * scale, -t * scale), axis=-1)
    out[depth_edges(z, max_jump) | ~np.isfinite(scale)] = np.nan
    return out


def incidence_angles(
    depth: np.ndarray, K: np.ndarray, normals: np.ndarray | None = None, max_jump: float = EDGE_JUMP_M
) -> np.ndarray:
    """(H, W) incidence angle in degrees, [0, 90], between the surface normal and the viewing ray.

    The viewing ray runs from the back-projected point to the camera origin; the normal's sign is ignored.
    Normals are computed from `depth` as in `surface_normals` unless `normals` (H, W, 3, camera frame,
    any length) is given. NaN where the depth is NaN or the normal is undefined (NaN / zero length; for
    computed normals also next to NaN pixels and at depth jumps > max_jump metres). Same dtype as depth.
    """
    z = _check_depth(depth, min_size=2)
    fx, fy, cx, cy = _check_K(K)
    with np.errstate(invalid="ignore", divide="ignore"):
        if normals is None:
            cos = _incidence_cos(z, fx, fy, cx, cy)
        else:
            normals = np.asarray(normals)
            if normals.shape != z.shape + (3,):
                raise ValueError(
                    f"normals must have shape (H, W, 3) = {z.shape + (3,)} (camera frame), got {normals.shape}"
                )
            n = normals.astype(z.dtype, copy=False)
            x, y = _rays(z.shape, fx, fy, cx, cy, z.dtype)
            dot = n[..., 0] * x + n[..., 1] * y + n[..., 2]
            cos = np.abs(dot) / np.sqrt(np.einsum("ijk,ijk->ij", n, n) * (x * x + y * y + 1))
            cos[np.isnan(z)] = np.nan
        ang = np.degrees(np.arccos(np.minimum(cos, 1)))  # NaN (incl. 0/0) stays NaN
    if normals is None:
        ang[depth_edges(z, max_jump)] = np.nan
    return ang


# ----------------------------------------------------------------------------- models

def _gaussian(z: np.ndarray, percent: float, rng: np.random.Generator) -> np.ndarray:
    sigma = z * (percent / 100.0)
    return z + np.clip(rng.standard_normal(z.shape), -1.0, 1.0) * sigma


@lru_cache(maxsize=32)
def _zoom_matrix(n_in: int, n_out: int) -> np.ndarray:
    """(n_out, n_in) matrix M with M @ x == scipy.ndimage.zoom(x, n_out / n_in, order=3) for 1-D x."""
    m = zoom(np.eye(n_in), (n_out / n_in, 1.0), order=3)
    assert m.shape == (n_out, n_in)
    m.setflags(write=False)
    return m


def _upsample_bicubic(grid: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Same as scipy.ndimage.zoom(grid, shape / grid.shape, order=3) (the spline zoom is separable and
    linear), computed as two small matrix products: ~30x faster at 640x480."""
    return _zoom_matrix(grid.shape[0], shape[0]) @ grid @ _zoom_matrix(grid.shape[1], shape[1]).T


def _dexnet(z: np.ndarray, k: float, gp_sigma: float, r: int, rng: np.random.Generator) -> np.ndarray:
    H, W = z.shape
    g = rng.gamma(shape=k, scale=1.0 / k)
    grid = rng.normal(0.0, gp_sigma, size=(max(1, H // r), max(1, W // r)))
    return z * g + _upsample_bicubic(grid, (H, W))


def _grazing(
    z_out: np.ndarray, z_geom: np.ndarray, K: np.ndarray, grazing_deg: float, rng: np.random.Generator,
    normals: np.ndarray | None,
) -> np.ndarray:
    """Drop pixels of z_out with p = clip((angle - grazing_deg) / (90 - grazing_deg), 0, 1), angle from
    z_geom (float32 is plenty: angle error < 0.01 deg); p = 1 where the angle is undefined or at edges."""
    ang = incidence_angles(z_geom.astype(np.float32), K, normals)
    if normals is not None:
        ang[depth_edges(z_geom)] = np.nan
    p = np.subtract(ang, grazing_deg, out=ang)
    p /= 90.0 - grazing_deg
    # keep iff U >= p with U ~ U[0, 1): same as U >= clip(p, 0, 1); NaN p (undefined normal) -> dropped
    with np.errstate(invalid="ignore"):
        drop = ~(rng.random(z_out.shape) >= p)
    out = z_out.copy()
    out[drop] = np.nan
    return out


def apply_noise(
    depth: np.ndarray,
    K: np.ndarray,
    cfg: NoiseConfig,
    rng: np.random.Generator,
    normals: np.ndarray | None = None,
) -> np.ndarray:
    """Noisy copy of a depth image: (H, W) z-depth in metres (camera optical frame), NaN = no measurement.

    Applies the models named in cfg.models in the fixed order gaussian -> dexnet -> grazing (each at most
    once; "none" is ignored). Returns a new array of the same dtype; NaN pixels stay NaN; `depth` is not
    modified. K: 3x3 intrinsics (pixel centres at integer coordinates). normals: optional (H, W, 3)
    camera-frame surface normals used by "grazing" instead of normals estimated from `depth` (depth
    discontinuities are dropped either way). All randomness comes from `rng` (a fixed number of draws per
    model, so the output is reproducible from its seed).
    """
    z = _check_depth(depth)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator (e.g. np.random.default_rng(cfg.seed)), got {type(rng)}")
    _check_K(K)
    models = _check_cfg(cfg)
    if not models:
        return z.copy()
    if "grazing" in models:
        _check_depth(z, min_size=2)
    out = z.astype(np.float64)  # always a copy
    if "gaussian" in models:
        out = _gaussian(out, cfg.gaussian_percent, rng)
    if "dexnet" in models:
        out = _dexnet(out, cfg.gamma_shape, cfg.gp_sigma, int(cfg.gp_rescale), rng)
    if "grazing" in models:
        out = _grazing(out, z, K, cfg.grazing_deg, rng, normals)
    return out.astype(z.dtype, copy=False)
