"""HAF state vector: known heights on a known grid."""
import math

import numpy as np
import pytest

from avlib.geometry import Viewpoint
from avlib.policies.haf import haf_vector


def box_points(lo, hi, step=0.0025):
    g = [np.arange(lo[k], hi[k] + 1e-9, step) for k in range(3)]
    X, Y, Z = np.meshgrid(*g, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)


@pytest.mark.parametrize("n", [5, 7])
def test_length_is_2n2_plus_2(n):
    obj = box_points([0.4, -0.05, 0.13], [0.5, 0.05, 0.17])
    v = haf_vector(obj, np.zeros((0, 3)), Viewpoint(180, 45), n=n)
    assert v.shape == (2 * n * n + 2,)
    assert v[-2] == pytest.approx(math.pi) and v[-1] == pytest.approx(math.pi / 4)


def test_known_box_heights():
    # a 10 x 10 cm footprint: a 2 cm tall slab, with a 6 cm tall block on the far (+x) fifth
    slab = box_points([0.40, -0.05, 0.125], [0.50, 0.05, 0.145])
    tower = box_points([0.4825, -0.05, 0.125], [0.50, 0.05, 0.185])
    v = haf_vector(np.vstack([slab, tower]), np.zeros((0, 3)), Viewpoint(180, 30), n=5)
    om = v[:25].reshape(5, 5)
    assert np.allclose(om[0], 6.0)  # row 0 = largest x: the tower, 6 cm
    assert np.allclose(om[1:], 2.0)
    assert np.allclose(v[25:50], 0.0)


def test_unexplored_map_uses_3L_square_and_height_window():
    obj = box_points([0.40, -0.05, 0.125], [0.50, 0.05, 0.165])  # L = 0.1, z0 = 0.125, top 0.165
    # an unexplored column behind the object (+x, inside the 0.3 m square), 3 cm tall
    U = box_points([0.56, -0.01, 0.125], [0.57, 0.01, 0.155])
    far = box_points([0.70, 0.0, 0.13], [0.71, 0.01, 0.15])  # outside the 3L square: ignored
    high = box_points([0.44, 0.0, 0.30], [0.45, 0.01, 0.31])  # above top + 5 cm: ignored
    v = haf_vector(obj, np.vstack([U, far, high]), Viewpoint(0, 0), n=5)
    um = v[25:50].reshape(5, 5)
    # 3L square spans x in [0.30, 0.60]: x = 0.56..0.57 is cell 4 -> row 0; y ~ 0 -> col 2
    assert um[0, 2] == pytest.approx(3.0, abs=1e-6)
    assert np.count_nonzero(um) == 1


def test_empty_object_cloud_is_a_clear_error():
    with pytest.raises(ValueError, match="needs object points"):
        haf_vector(np.zeros((0, 3)), np.zeros((0, 3)), Viewpoint(0, 0))
