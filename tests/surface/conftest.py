"""Shared references of the surface tests."""

import warnings

import numpy as np
import pytest

from skrbf import ThinPlateSplineRegressor
from skrbf._core import _kernel, _multi
from skrbf.exceptions import ConditioningWarning
from skrbf.surface import _frames, _local
from skrbf.surface._frames import local_rows


def _naive_blend(sm, X, rho, power=2.0):
    """``X`` smoothed by a one-pass ``blend=True`` smoother, computed naively.

    Every kept neighbourhood of ``sm`` (fitted on ``X`` with ``degree=1``
    and the one ``rho``) is fitted on its own by
    :class:`~skrbf.ThinPlateSplineRegressor` in its frame and evaluated at
    all of its members; each point moves by the mean of those estimates
    with the weights ``(1 - q**2)**power`` along the frames' normals.
    """
    frames = sm._pass.frames
    n = X.shape[0]
    idx, local = local_rows(frames, sm._data_scaled, np.arange(n))
    sums = np.zeros((n, 3))
    weights = np.zeros(n)
    for i in range(n):
        L = local[i]
        reg = ThinPlateSplineRegressor(rho=rho, degree=1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConditioningWarning)
            reg.fit(L[:, :2], L[:, 2])
        d2 = ((L[:, :2] - L[0, :2]) ** 2).sum(axis=1)
        w = (1 - d2 / d2.max()) ** power
        move = (reg.predict(L[:, :2]) - L[:, 2]) * frames.radius[i]
        for m, j in enumerate(idx[i]):
            sums[j] += w[m] * move[m] * frames.basis[i, 2]
            weights[j] += w[m]
    return X + sums / weights[:, None]


@pytest.fixture
def naive_blend():
    """The naive reference of ``blend=True`` (see :func:`_naive_blend`)."""
    return _naive_blend


#: The fitted attributes two smoothers that made the same fit share exactly.
FITTED_ATTRIBUTES = (
    "smoothed_points_",
    "normals_",
    "frame_normals_",
    "outlier_score_",
    "outlier_mask_",
    "rho_",
    "degree_",
    "pass_scores_",
    "noise_estimate_",
    "blend_power_",
    "n_passes_",
    "refine_",
    "blend_",
    "n_neighbors_",
    "neighbors_",
)


def _same_fit(a, b):
    """Assert that the fitted smoothers ``a`` and ``b`` made one fit (``FITTED_ATTRIBUTES``)."""
    for name in FITTED_ATTRIBUTES:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.fixture
def same_fit():
    """:func:`_same_fit`: two fitted smoothers made the same fit, attribute by attribute."""
    return _same_fit


def _fit_on_threads(monkeypatch, smoother, points, n_threads):
    """``smoother`` fitted to ``points`` on ``n_threads`` threads, in small blocks.

    Every threaded unit (fits, selection, frames) gets many blocks and tasks,
    so that results that do not depend on the threads are tested as such.
    """
    with monkeypatch.context() as m:
        for module in (_kernel, _multi, _local, _frames):
            m.setattr(module, "default_n_threads", lambda: n_threads)
        m.setattr(_multi, "FIT_BLOCK", 16)
        m.setattr(_multi, "SELECT_BLOCK", 8)
        m.setattr(_local, "SELECT_BLOCK", 8)
        m.setattr(_frames, "FRAME_CHUNK", 128)
        m.setattr(_frames, "FRAME_TASK", 32)
        m.setattr(_local, "_FIT_TASK", 20)
        return smoother.fit(points)


@pytest.fixture
def fit_on_threads(monkeypatch):
    """:func:`_fit_on_threads` with this test's ``monkeypatch``: ``(smoother, points, n)``."""
    return lambda smoother, points, n_threads: _fit_on_threads(
        monkeypatch, smoother, points, n_threads
    )
