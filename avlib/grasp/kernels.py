"""Compiled kernel of grasp synthesis's no-grasp proof (avlib.jit; None without numba)."""
from __future__ import annotations

import math

from avlib.jit import njit

QUALITY_MARGIN_DEG = 1e-6  # far above the rounding of two arccos of the same argument (about 1e-13 deg)
COSINE_MARGIN = 1e-12  # added to each |cos|: far above the rounding of a dot product of unit-scale vectors (1e-15),
# which arccos near 1 would magnify (one ulp below 1 is already 8.5e-7 deg)
WIDTH_MARGIN = 1e-9  # m, far above the rounding of a distance below 0.1 m (about 1e-17 m)


def _pair_may_exist_py(P, N, radius, voxel, max_width, min_quality):
    """Whether some pair of the points P (n,3) with unit normals N (n,3) (world m) may be an antipodal pair of
    `_antipodal_pairs` (distance <= radius, distance + voxel <= max_width, quality 180 - (A + B) >= min_quality
    deg). Every pair is tested in float64, with margins that cover the rounding of the numpy computation: radius
    and width up by WIDTH_MARGIN (and the radius by a 1e-9 fraction), each |cos| up by COSINE_MARGIN, the quality
    limit down by QUALITY_MARGIN_DEG. So False means that `_antipodal_pairs` finds no pair; True only that it may."""
    n = P.shape[0]
    r = radius * (1.0 + 1e-9) + WIDTH_MARGIN
    r2 = r * r
    # both angles <= 180 - min_quality: |d . n| >= cos(that) |d| for either normal (a margin of 1e-3 on the square);
    # no pre-filter when that angle is near 90 deg or more (its cosine would drown in the dot product's rounding)
    c = math.cos(math.radians(min(90.0, max(0.0, 180.0 - min_quality))))
    c2 = c * c * (1.0 - 1e-3) if c > 1e-6 else 0.0
    w_max = max_width + WIDTH_MARGIN
    q_min = min_quality - QUALITY_MARGIN_DEG
    for i in range(n):
        for j in range(i + 1, n):
            dx = P[j, 0] - P[i, 0]
            dy = P[j, 1] - P[i, 1]
            dz = P[j, 2] - P[i, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 > r2 or d2 == 0.0:
                continue
            ca = dx * N[i, 0] + dy * N[i, 1] + dz * N[i, 2]
            if ca * ca < c2 * d2:
                continue
            cb = dx * N[j, 0] + dy * N[j, 1] + dz * N[j, 2]
            if cb * cb < c2 * d2:
                continue
            dist = math.sqrt(d2)
            if dist + voxel > w_max:
                continue
            a = min(1.0, abs(ca) / dist + COSINE_MARGIN)  # never below the numpy search's cosine: angles never above
            b = min(1.0, abs(cb) / dist + COSINE_MARGIN)
            if 180.0 - (math.degrees(math.acos(a)) + math.degrees(math.acos(b))) >= q_min:
                return True
    return False


pair_may_exist = njit(_pair_may_exist_py)
