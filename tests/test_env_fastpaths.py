"""The environment's hot-path helpers give exactly (bit for bit) what the plain NumPy forms give."""

import numpy as np
import pytest

from nsb_gym.envs.core.geometry import norm, roll_rows
from nsb_gym.envs.core.observe import _k_nearest, kd_neighbours, pair_sq_distances


def _reference_k_nearest(p, k):
    diff = p[:, None, :] - p[None, :, :]
    d2 = np.einsum("ijk,ijk->ij", diff, diff)
    np.fill_diagonal(d2, np.inf)
    kk = min(k, p.shape[0] - 1)
    j = np.argsort(d2, axis=1, kind="stable")[:, :kk]
    return d2, j, np.isfinite(np.take_along_axis(d2, j, axis=1))


@pytest.mark.parametrize("n", [2, 3, 6, 7, 50, 96])
@pytest.mark.parametrize("k", [1, 3, 5, 8])
def test_k_nearest_matches_stable_sort(n, k):
    rng = np.random.default_rng(n * 10 + k)
    p = rng.uniform(0.0, 2.0, (n, 2))
    # exact ties: robots on a grid (equal distances to several neighbours) and coincident pairs
    p[: n // 2] = np.round(p[: n // 2] * 4) / 4
    if n > 3:
        p[1] = p[0]
    d2_ref, j_ref, found_ref = _reference_k_nearest(p, k)
    d2 = pair_sq_distances(p)
    assert d2.tobytes() == d2_ref.tobytes()
    j, found = _k_nearest(p, k, d2=d2)
    np.testing.assert_array_equal(j, j_ref)
    np.testing.assert_array_equal(found, found_ref)


def test_k_nearest_tree_path():
    rng = np.random.default_rng(1)
    p = rng.uniform(0.0, 5.0, (150, 2))
    j, found = _k_nearest(p, 3)
    d, jt = kd_neighbours(p, 4)
    np.testing.assert_array_equal(j, jt[:, 1:])
    assert found.all()
    _, j_ref, _ = _reference_k_nearest(p, 3)
    np.testing.assert_array_equal(j, j_ref)  # no ties among random points


def test_norm_and_roll_rows_are_numpy_exact():
    rng = np.random.default_rng(2)
    for shape in [(2,), (6, 2), (1, 2), (7,)]:
        x = rng.normal(size=shape) * 1e-3
        assert norm(x) == float(np.linalg.norm(x))
        if len(shape) > 0 and shape[0] > 0:
            for s in (1, -1):
                assert roll_rows(x, s).tobytes() == np.roll(x, s, axis=0).tobytes()
