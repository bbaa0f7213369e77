"""The bootstrap leave-one-out cross-validation splitter."""

from numbers import Integral

from sklearn.utils import check_array, check_random_state
from sklearn.utils._param_validation import validate_parameter_constraints
from sklearn.utils.validation import _num_samples

from .._core._bootstrap import check_splits, draw_bootstrap
from .._core._path import polynomial_accept
from .._input import NumberInterval

__all__ = ["BootstrapLOOSplitter"]


class BootstrapLOOSplitter:
    """Bootstrap leave-one-out cross-validator.

    Each split draws ``n_samples`` indices with replacement. The training
    set is the sorted set of *unique* drawn indices (repeated draws are
    united, as in Liew, Ramli & Majid 2016, Sect. 2.3.2, so a model is fitted
    on about ``0.632 * n_samples`` distinct points); the test set is the
    sorted out-of-bag indices, the points that were not drawn.

    Works with every scikit-learn tool that takes a ``cv`` argument
    (``cross_val_score``, ``cross_validate``, ``GridSearchCV``,
    ``RandomizedSearchCV``, ``validation_curve``, ...).

    .. warning::
        ``GridSearchCV`` and ``cross_val_score`` average the *per-split*
        scores. That split mean is **not** the bootstrap leave-one-out error
        of the paper's Eq. 7 (Efron's ``Err(1)``), which first averages, for
        each point, its losses over the splits that left it out, and then
        averages over points. The two weight points differently and differ in
        general. For Eq. 7 use :func:`bootstrap_loo_error` or
        :class:`BootstrapLOOSearchCV`, which also give the .632 and .632+
        estimators.

    Read more in the :ref:`User Guide <bootstrap>`.

    Parameters
    ----------
    n_bootstraps : int, default=50
        Number of bootstrap sets (the paper's ``B``), at least 1.
    random_state : int, RandomState instance or None, default=None
        Controls the draws. Pass an int for splits that are the same on
        every call of :meth:`split` (and hence for every ``n_jobs``).
    polynomial_degree : int or None, default=None
        When set, a bootstrap set whose distinct training points cannot
        determine a polynomial of this degree in the features of ``X``
        (fewer points than its terms, or all of them on a line, plane,
        conic, ...) is discarded and drawn again, so that a thin plate
        spline of this degree can be fitted on every training set. ``X``
        must then be numeric. ``ThinPlateSplineCV`` and
        ``BootstrapLOOSearchCV`` (for a ``ThinPlateSplineRegressor``) draw
        their default splits this way.

    Notes
    -----
    A draw that leaves no point out of the bag would give an empty test
    set. It is discarded and drawn again, so every split has a non-empty
    test set. The chance of such a draw is ``n! / n**n``: 1/2 for
    ``n = 2``, 0.22 for ``n = 3``, below 4e-4 from ``n = 10`` on, so this
    only ever matters for tiny samples. ``n_samples = 1`` cannot be split
    and raises a ``ValueError``.

    With ``polynomial_degree``, a draw is also redrawn while it holds fewer
    distinct points than the polynomial has terms ``m``: the chance is that
    of fewer than ``m`` distinct values in ``n`` draws, e.g. for degree 2 in
    2-D (``m = 6``) 0.61 at ``n = 8``, 0.15 at ``n = 10``, 0.016 at
    ``n = 12``, 1.8e-4 at ``n = 15``; for degree 1 in 2-D (``m = 3``) 0.34 at
    ``n = 4``, 0.020 at ``n = 6``, 4.6e-6 at ``n = 10``. Redraws come from the
    same ``random_state``, so the splits stay deterministic; splits that
    needed no redraw are the same as without ``polynomial_degree`` until the
    first redraw. When no set can both determine the polynomial and leave a
    point out (``n <= m``, or 1000 draws in a row fail) ``split`` raises a
    ``ValueError``.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf.model_selection import BootstrapLOOSplitter
    >>> X = np.arange(10).reshape(5, 2)
    >>> cv = BootstrapLOOSplitter(n_bootstraps=3, random_state=0)
    >>> cv.get_n_splits(X)
    3
    >>> for train, test in cv.split(X):
    ...     print("train:", train, "test:", test)
    train: [0 3 4] test: [1 2]
    train: [0 1 2 4] test: [3]
    train: [0 1 4] test: [2 3]
    """

    _parameter_constraints: dict = {
        "n_bootstraps": [NumberInterval(Integral, 1, None, closed="left")],
        "random_state": ["random_state"],
        "polynomial_degree": [None, NumberInterval(Integral, 1, None, closed="left")],
    }

    def __init__(self, n_bootstraps=50, *, random_state=None, polynomial_degree=None):
        validate_parameter_constraints(
            self._parameter_constraints,
            {
                "n_bootstraps": n_bootstraps,
                "random_state": random_state,
                "polynomial_degree": polynomial_degree,
            },
            caller_name=type(self).__name__,
        )
        self.n_bootstraps = n_bootstraps
        self.random_state = random_state
        self.polynomial_degree = polynomial_degree

    def split(self, X, y=None, groups=None):
        """Generate indices to split data into training and test set.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training data; only its length is used.
        y : array-like of shape (n_samples,), default=None
            Always ignored, exists for compatibility.
        groups : array-like of shape (n_samples,), default=None
            Always ignored, exists for compatibility.

        Yields
        ------
        train : ndarray
            The sorted unique indices drawn for this bootstrap set.
        test : ndarray
            The sorted out-of-bag indices, never empty.

        Raises
        ------
        ValueError
            If ``X`` has fewer than 2 samples, or (with
            ``polynomial_degree``) no bootstrap set can determine the
            polynomial.
        """
        n_samples = _num_samples(X)
        rng = check_random_state(self.random_state)
        accept = None
        if self.polynomial_degree is not None:
            Xa = check_array(X, dtype=float)
            accept = polynomial_accept(Xa, self.polynomial_degree)
        yield from draw_bootstrap(
            n_samples, self.n_bootstraps, rng, accept=accept, degree=self.polynomial_degree
        )

    def get_n_splits(self, X=None, y=None, groups=None):
        """Return the number of splitting iterations, ``n_bootstraps``.

        Parameters
        ----------
        X, y, groups : object
            Always ignored, exist for compatibility.

        Returns
        -------
        n_splits : int
            Number of bootstrap sets.
        """
        return int(self.n_bootstraps)

    def __repr__(self):
        degree = self.polynomial_degree
        degree = "" if degree is None else f", polynomial_degree={degree}"
        return (
            f"{type(self).__name__}(n_bootstraps={self.n_bootstraps}, "
            f"random_state={self.random_state!r}{degree})"
        )


def check_bootstrap_splits(cv, X, y=None, *, name="cv"):
    """Materialize ``cv`` (``None`` means ``BootstrapLOOSplitter()``) into checked splits."""
    if cv is None:
        cv = BootstrapLOOSplitter()
    return check_splits(cv, X, y, name=name)
