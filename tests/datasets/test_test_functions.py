"""The classic test functions and their sampler."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from skrbf.datasets import classic_function, franke, make_classic
from skrbf.datasets._test_functions import CLASSIC_FUNCTIONS


def test_names_and_dimensions():
    assert set(CLASSIC_FUNCTIONS) >= {"franke", "cliff", "saddle", "gentle", "steep", "sphere"}
    dims = {name: make_classic(name, 5, random_state=0)[0].shape[1] for name in CLASSIC_FUNCTIONS}
    assert sorted(set(dims.values())) == [1, 2, 3]


def test_known_values():
    X = np.array([[0.5, 0.5]])
    assert_allclose(classic_function("gentle", X), [1 / 3])
    assert_allclose(classic_function("steep", X), [1 / 3])
    assert_allclose(classic_function("sphere", X), [8 / 9 - 0.5])
    assert_allclose(classic_function("cliff", X), [1 / 9])
    assert_allclose(classic_function("saddle", [[1 / 3, 0.0]]), [2.25 / 6])
    assert_allclose(classic_function("franke", X), franke(X))
    # The 3-D Franke function reduces to a 2-D-like profile: check its first
    # term's peak at (2/9, 2/9, 2/9) numerically dominates.
    peak = classic_function("franke_3d", [[2 / 9, 2 / 9, 2 / 9]])
    assert peak[0] > classic_function("franke_3d", [[0.9, 0.9, 0.1]])[0]
    # Wahba's curve: f(0) = 0, and its closed form elsewhere.
    t = np.array([[0.0], [0.3]])
    want = 4.26 * (np.exp(-3.25 * t) - 4 * np.exp(-6.5 * t) + 3 * np.exp(-9.75 * t))
    assert_allclose(classic_function("wahba_1d", t), want[:, 0])


def test_make_classic_noise_and_reproducibility():
    X1, y1, f1 = make_classic("saddle", 4000, noise=0.1, random_state=1, return_truth=True)
    X2, y2 = make_classic("saddle", 4000, noise=0.1, random_state=1)
    assert_allclose(X1, X2)
    assert_allclose(y1, y2)
    assert_allclose(f1, classic_function("saddle", X1))
    g = np.linspace(0, 1, 401)
    G = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    v = classic_function("saddle", G)
    rng_ = v.max() - v.min()
    assert abs(np.std(y1 - f1) / (0.1 * rng_) - 1) < 0.05
    _Xt, yt, ft = make_classic(
        "saddle", 4000, noise=0.1, noise_kind="student_t", random_state=1, return_truth=True
    )
    e = yt - ft
    assert abs(np.std(e) / (0.1 * rng_) - 1) < 0.2
    kurt = np.mean(e**4) / np.mean(e**2) ** 2
    assert kurt > 4  # heavy tails (Gaussian: 3)


def test_outliers_and_clustered_sites():
    X, y, f = make_classic(
        "franke",
        200,
        noise=0.01,
        noise_kind="outliers",
        sites="clustered",
        random_state=0,
        return_truth=True,
    )
    assert np.all((X >= 0) & (X <= 1))
    big = np.abs(y - f) > 0.3
    assert big.sum() == 4  # 2% of 200
    # clustered sites are denser than uniform: smaller mean nearest-neighbour distance
    from scipy.spatial import cKDTree

    Xu, _ = make_classic("franke", 200, random_state=0)
    nn = lambda Z: cKDTree(Z).query(Z, k=2)[0][:, 1].mean()  # noqa: E731
    assert nn(X) < nn(Xu)


@pytest.mark.parametrize(
    "bad",
    [
        {"name": "nope"},
        {"noise": -1.0},
        {"sites": "grid"},
        {"noise_kind": "cauchy"},
        {"n_samples": 0},
    ],
)
def test_bad_parameters(bad):
    kwargs = {"name": "franke", "n_samples": 10, **bad}
    with pytest.raises(ValueError):
        make_classic(**kwargs)


def test_classic_function_bad_input():
    with pytest.raises(ValueError, match="name"):
        classic_function("nope", [[0.0, 0.0]])
    with pytest.raises(ValueError, match="shape"):
        classic_function("wahba_1d", [[0.0, 0.0]])
