"""LocalTPSSmoother gives the same results, bit for bit, on any number of threads.

The fits, the selection's decompositions, the blended selection's path fits,
the frames and the outlier scores run in blocks on the threads of the
process (``default_n_threads``); here the blocks are made small, so that
every unit has many of them, and one thread is compared with three (more
threads than blocks in flight, and than cores, on purpose).
"""

import numpy as np
import pytest

from skrbf.datasets import add_noise, make_surface_cloud
from skrbf.surface import LocalTPSSmoother, _frames, _local


@pytest.fixture(scope="module")
def cloud():
    clean = make_surface_cloud("torus", 500, random_state=0).points
    return add_noise(clean, 1.0, random_state=1)


def _fit(fit_on_threads, points, n_threads, **params):
    sm = LocalTPSSmoother(20, n_select=120, chunk_size=70, random_state=0, **params)
    return fit_on_threads(sm, points, n_threads)


@pytest.mark.parametrize(
    "params",
    [
        {},
        {"blend": True},
        {"n_passes": 2},
        {"n_passes": 2, "refine": "planes"},
        {"n_passes": 2, "refine": "fit"},
        {"n_passes": 2, "refine": "subset"},
        {"n_passes": 2, "refine": "subset", "selection": "local"},
        {"criterion": "gcv", "selection": "local"},
    ],
    ids=[
        "default",
        "blend",
        "two passes",
        "two passes, planes",
        "two passes, fit",
        "two passes, subset",
        "two passes, subset, local",
        "local gcv",
    ],
)
def test_same_results_on_one_and_three_threads(fit_on_threads, cloud, params, same_fit):
    one = _fit(fit_on_threads, cloud, 1, **params)
    three = _fit(fit_on_threads, cloud, 3, **params)
    same_fit(three, one)
    for degree, curve in one.selection_curves_.items():
        np.testing.assert_array_equal(three.selection_curves_[degree], curve)
    # the fitted surfaces too: transform refits the same problems
    np.testing.assert_array_equal(three.transform(cloud[:50]), one.transform(cloud[:50]))


@pytest.mark.parametrize("params", [{}, {"blend": True}, {"n_passes": 2, "refine": "subset"}])
def test_task_sizes_do_not_change_the_bits(cloud, monkeypatch, params):
    # the fits go in tasks of _FIT_TASK rows and the frames in tasks of
    # FRAME_TASK, but what is summed is summed by chunks (chunk_size,
    # FRAME_CHUNK): other task sizes give the same bits
    ref = LocalTPSSmoother(20, n_select=120, chunk_size=70, random_state=0, **params).fit(cloud)
    with monkeypatch.context() as m:
        m.setattr(_local, "_FIT_TASK", 9)
        m.setattr(_frames, "FRAME_TASK", 64)
        m.setattr(_local, "SELECT_BLOCK", 5)
        got = LocalTPSSmoother(20, n_select=120, chunk_size=70, random_state=0, **params)
        got.fit(cloud)
    for name in ("smoothed_points_", "normals_", "outlier_score_", "pass_scores_"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))


@pytest.mark.parametrize("criterion", ["loo", "gcv", "bootstrap_loo"])
def test_curves_of_all_degrees_at_once(cloud, criterion):
    # one kernel per block for both degrees, blocks on threads: the curves of
    # _criterion_curves degree by degree
    sm = LocalTPSSmoother(20, criterion=criterion, n_bootstraps=4, random_state=0).fit(cloud)
    frames = sm._pass.frames
    settings = sm._settings()
    source = _local._local_source(frames, sm._data_scaled)
    rows = np.arange(0, 500, 3)
    rhos = _local.DEFAULT_RHOS[1:]
    both = _local._criterion_curves_degrees(source, rows, rhos, np.random.RandomState(0), settings)
    rng = np.random.RandomState(0)
    for deg in settings.degrees:
        one = _local._criterion_curves(source, rows, deg, rhos, rng, settings)
        np.testing.assert_array_equal(both[deg][0], one[0])
        np.testing.assert_array_equal(both[deg][1], one[1])
