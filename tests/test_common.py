"""scikit-learn's estimator checks for every public skrbf estimator.

Each expected failure is listed with its reason: a mathematical one (the
check's data cannot determine a thin plate spline), the domain of the
estimator (point clouds in 3-D), or a bug in another part of the package,
named so that its owner can fix it (the entry then has to go).
"""

from sklearn.utils.estimator_checks import parametrize_with_checks

from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf.model_selection import BootstrapLOOSearchCV
from skrbf.surface import LocalTPSSmoother

# The check fits 15 samples (fewer after zero weights) with 30 features. A
# thin plate spline needs its polynomial part (degree >= 1, because r^2 log r
# is only conditionally positive definite of order 2) to be determined by the
# data: at least d + 1 = 31 affinely independent points. No such spline
# exists for this data, so fit raises a ValueError. Weight/repetition
# equivalence itself is tested in
# tests/test_tps.py::test_integer_weights_equal_repeated_rows.
_TOO_FEW_POINTS = (
    "needs n_features + 1 affinely independent points; the check has 30 features "
    "and at most 15 samples"
)
# Bootstrap training sets hold ~63% of the distinct points: on the check's
# small data sets (few samples, up to 10 features) some set has fewer than
# n_features + 1 distinct points, so the spline of that set is undefined and
# the bootstrap criterion cannot be computed (issue 10 item 7: the engine may
# redraw such sets deterministically; then these entries go).
_BOOTSTRAP_SETS_TOO_SMALL = (
    "a bootstrap set of the check's small data has fewer than n_features + 1 "
    "distinct points, which a degree-1 spline needs"
)
# LocalTPSSmoother smooths surfaces in R^3: it takes point clouds of shape
# (n_points, 3) only (PCA frames, normals and a height function over the
# tangent plane are defined for 3-D points), so every check that fits other
# numbers of features gets its ValueError.
_POINT_CLOUDS_ONLY = "takes 3-D point clouds of shape (n_points, 3) only"

EXPECTED_FAILED = {
    "ThinPlateSplineRegressor": {
        "check_sample_weight_equivalence_on_dense_data": _TOO_FEW_POINTS,
    },
    "ThinPlateSplineCV": {
        "check_sample_weight_equivalence_on_dense_data": _TOO_FEW_POINTS,
        "check_regressor_multioutput": _BOOTSTRAP_SETS_TOO_SMALL,
    },
    "BootstrapLOOSearchCV": {
        "check_sample_weight_equivalence_on_dense_data": _TOO_FEW_POINTS,
    },
    "LocalTPSSmoother": {
        **{
            name: _POINT_CLOUDS_ONLY
            for name in (
                "check_estimators_overwrite_params",
                "check_estimators_fit_returns_self",
                "check_readonly_memmap_input",
                "check_n_features_in_after_fitting",
                "check_positive_only_tag_during_fit",
                "check_estimators_dtypes",
                "check_dtype_object",
                "check_fit2d_1sample",
                "check_fit2d_1feature",
                "check_fit_idempotent",
                "check_fit_check_is_fitted",
                "check_n_features_in",
            )
        },
    },
}


def _expected_failed_checks(estimator):
    return EXPECTED_FAILED.get(type(estimator).__name__, {})


# degree=2 is not run through the checks: they fit 20 samples with 5 features,
# fewer than the 21 points a quadratic in 5 variables needs (see the reason
# above); degree 2 is covered by tests/test_tps.py and the property tests.
@parametrize_with_checks(
    [
        ThinPlateSplineRegressor(),
        ThinPlateSplineRegressor(rho=0.1),
        ThinPlateSplineCV(rhos=[0.0, 0.1, 1.0], n_bootstraps=5, random_state=0),
        # As scikit-learn tests its own searches: with a small grid.
        BootstrapLOOSearchCV(
            ThinPlateSplineRegressor(), {"rho": [0.0, 0.1]}, n_bootstraps=5, random_state=0
        ),
        LocalTPSSmoother(n_neighbors=10, degree=1, n_bootstraps=5, random_state=0),
    ],
    expected_failed_checks=_expected_failed_checks,
)
def test_sklearn_compatible_estimator(estimator, check):
    check(estimator)
