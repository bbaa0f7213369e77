"""Bootstrap sets, losses and the error estimators built from them.

Plain numpy: the splitter, the error functions and the searches of
:mod:`skrbf.model_selection`, and :class:`skrbf.ThinPlateSplineCV`, all use
these same definitions.

Notation (Liew, Ramli & Majid 2016, Sect. 2.3; Efron & Tibshirani 1997):
``err`` is the training error (Eq. 6), ``Err1`` the bootstrap leave-one-out
error (Eq. 7), ``gamma`` the no-information error rate.
"""

import warnings

import numpy as np

__all__ = [
    "BOOTSTRAP_COLUMNS",
    "BUILTIN_LOSSES",
    "MAX_REDRAWS",
    "OOBAccumulator",
    "check_splits",
    "draw_bootstrap",
    "losses_per_column",
    "no_information_error",
    "pointwise_loss",
    "positive_splits",
    "resolve_loss",
    "summarize",
    "warn_never_out_of_bag",
]

#: The columns :func:`summarize` derives from out-of-bag losses.
BOOTSTRAP_COLUMNS = (
    "bootstrap_loo_error",
    "error_632",
    "error_632plus",
    "split_mean_error",
    "relative_overfitting_rate",
)

#: Efron's .632 weight, ``1 - 1/e`` rounded as in Efron & Tibshirani (1997).
W632 = 0.632


def _absolute(y_true, y_pred):
    return np.abs(y_true - y_pred)


def _squared(y_true, y_pred):
    d = y_true - y_pred
    return d * d


BUILTIN_LOSSES = {"absolute": _absolute, "squared": _squared}


def resolve_loss(loss):
    """Return the elementwise loss function for ``"absolute"``, ``"squared"`` or a callable."""
    if callable(loss):
        return loss
    try:
        return BUILTIN_LOSSES[loss]
    except (KeyError, TypeError):
        raise ValueError(
            f"loss must be 'absolute', 'squared' or a callable; got {loss!r}."
        ) from None


def pointwise_loss(loss, y_true, y_pred):
    """Per-sample losses, shape ``(n,)``.

    A callable ``loss(y_true, y_pred)`` receives arrays of equal shape,
    ``(n,)`` or ``(n, n_targets)``, and returns per-sample losses of shape
    ``(n,)`` (or elementwise losses of the input's shape, which are then
    averaged over targets). Built-in losses average over targets.
    """
    fn = resolve_loss(loss)
    y_true = np.asarray(y_true, dtype=float)
    y_pred = np.asarray(y_pred, dtype=float).reshape(y_true.shape)
    out = np.asarray(fn(y_true, y_pred), dtype=float)
    if out.ndim == 2 and y_true.ndim == 2 and out.shape == y_true.shape:
        out = out.mean(axis=1)
    if out.shape != (y_true.shape[0],):
        raise ValueError(
            "loss must return one value per sample (shape (n_samples,)); "
            f"got shape {out.shape} for {y_true.shape[0]} samples."
        )
    return out


#: A bootstrap set that ``accept`` rejects is drawn again at most this many
#: times before :func:`draw_bootstrap` gives up with a ``ValueError``.
MAX_REDRAWS = 1000


def draw_bootstrap(n_samples, n_bootstraps, rng, *, accept=None, degree=None):
    """Draw bootstrap sets: each ``n_samples`` indices with replacement.

    Returns a list of ``(train, test)`` pairs: ``train`` the sorted unique
    drawn indices (repeated draws are united, as in the paper), ``test`` the
    sorted out-of-bag indices. A draw that leaves no out-of-bag point is
    discarded and drawn again, so every test set is non-empty; this can
    only matter for tiny samples (the chance is ``n! / n**n``, below 4e-4
    from ``n = 10`` on). Needs ``n_samples >= 2``.

    ``accept(train) -> bool``, when given, also rejects a draw (it is drawn
    again): e.g. :func:`~._path.determines_polynomial`, for sets whose
    distinct points cannot determine the polynomial part. At most
    :data:`MAX_REDRAWS` draws per set; then a ``ValueError`` (``degree``
    only shapes its hint).

    ``rng`` is a ``numpy.random.RandomState``; draws are consumed in order,
    so the result depends only on its state (and is the same as without
    ``accept`` while ``accept`` rejects nothing).
    """
    if n_samples < 2:
        raise ValueError(
            "Bootstrap leave-one-out needs at least 2 samples, so that a "
            f"bootstrap set can leave a point out; got n_samples = {n_samples}."
        )
    n_terms = getattr(accept, "n_terms", None)
    if n_terms is not None and n_samples <= n_terms:
        raise ValueError(_undrawable(n_samples, n_terms, degree))
    splits = []
    for _ in range(n_bootstraps):
        rejected = 0
        while True:
            drawn = rng.randint(0, n_samples, size=n_samples)
            in_bag = np.zeros(n_samples, dtype=bool)
            in_bag[drawn] = True
            if in_bag.all():
                continue
            train = np.flatnonzero(in_bag)
            if accept is None or accept(train):
                break
            rejected += 1
            if rejected >= MAX_REDRAWS:
                raise ValueError(_undrawable(n_samples, n_terms, degree, MAX_REDRAWS))
        splits.append((train, np.flatnonzero(~in_bag)))
    return splits


def _undrawable(n_samples, n_terms, degree, tries=None):
    what = f"the {n_terms} distinct points" if n_terms else "the points"
    hint = ", or degree=1" if degree is not None and degree > 1 else ""
    head = (
        f"no bootstrap set in {tries} draws" if tries else "no bootstrap set"
    ) + f" of the {n_samples} samples holds {what} that the polynomial part needs"
    return f"{head} while leaving a point out of the bag; use more samples{hint}."


class OOBAccumulator:
    """Sums of out-of-bag losses per point, for ``n_columns`` candidates.

    ``add(test, losses)`` with ``losses`` of shape ``(len(test), n_columns)``
    (or ``(len(test),)`` for one column) records one split. This is the one
    definition of the paper's Eq. 7 aggregation (:meth:`bootstrap_loo_error`)
    and of the per-split mean (:meth:`split_mean_error`).
    """

    def __init__(self, n_samples, n_columns=1):
        self.sums = np.zeros((n_samples, n_columns))
        self.counts = np.zeros(n_samples, dtype=np.int64)
        self.split_errors = []

    def add(self, test, losses):
        losses = np.asarray(losses, dtype=float).reshape(len(test), -1)
        self.sums[test] += losses
        self.counts[test] += 1
        self.split_errors.append(losses.mean(axis=0))

    def point_errors(self):
        """Mean out-of-bag loss per point (NaN where never out of bag)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.sums / self.counts[:, None]

    def bootstrap_loo_error(self, points=None):
        """Eq. 7 per column: per-point means, then the mean over points.

        Points never out of bag are left out of the mean (never counted as
        zero); ``points`` (an index, e.g. ``slice(0, k)``) restricts the mean
        further.
        """
        tested = self.counts > 0
        if points is not None:
            keep = np.zeros_like(tested)
            keep[points] = True
            tested &= keep
        return (self.sums[tested] / self.counts[tested, None]).mean(axis=0)

    def split_mean_error(self):
        """Mean of the per-split mean losses (what ``GridSearchCV`` reports)."""
        return np.mean(np.vstack(self.split_errors), axis=0)


def warn_never_out_of_bag(counts, *, stacklevel=2):
    """Warn when points were in every bootstrap set; return their indices.

    Such points have no out-of-bag loss and are left out of Eq. 7's mean
    (never counted as zero).
    """
    missing = np.flatnonzero(np.asarray(counts) == 0)
    if missing.size:
        warnings.warn(
            f"{missing.size} of {np.size(counts)} points were in every bootstrap set and "
            "are left out of the bootstrap leave-one-out mean (Eq. 7). Use more "
            "bootstrap sets (n_bootstraps).",
            UserWarning,
            stacklevel=stacklevel + 1,
        )
    return missing


def no_information_error(loss, y, y_pred):
    """Efron & Tibshirani's gamma: mean loss over all pairs ``(y_i, f(x_j))``.

    ``y`` and ``y_pred`` have shape ``(n,)`` or ``(n, n_targets)``; for a
    stack of predictions pass ``y_pred`` of shape ``(n, n_targets, k)`` and
    get ``k`` values. Exact in O(n log n) for the absolute loss and O(n) for
    the squared loss; a callable loss is evaluated over all ``n**2`` pairs in
    blocks.
    """
    y = np.asarray(y, dtype=float)
    y = y.reshape(y.shape[0], -1)
    F = np.asarray(y_pred, dtype=float)
    stacked = F.ndim == 3
    F = F.reshape(y.shape[0], y.shape[1], -1)  # (n, t, k)
    n, t, k = F.shape
    if loss == "squared":
        # mean_ij (y_i - f_j)^2 = mean(y^2) - 2 mean(y) mean(f) + mean(f^2)
        ym, y2 = y.mean(axis=0), (y * y).mean(axis=0)
        g = y2[:, None] - 2 * ym[:, None] * F.mean(axis=0) + (F * F).mean(axis=0)
        out = g.mean(axis=0)
    elif loss == "absolute":
        out = np.zeros(k)
        for c in range(t):
            Fs = np.sort(F[:, c, :], axis=0)  # (n, k)
            csum = np.vstack([np.zeros((1, k)), np.cumsum(Fs, axis=0)])
            total = csum[-1]
            ys = np.sort(y[:, c])  # the sum is over all i: sorted keys search 3x faster
            for j in range(k):
                pos = np.searchsorted(Fs[:, j], ys)
                below = csum[pos, j]
                # sum_j |y_i - f_j| = y_i*pos - below + (total - below) - y_i*(n - pos)
                s = ys * (2 * pos - n) + total[j] - 2 * below
                out[j] += s.sum() / n**2
        out /= t
    else:
        out = np.zeros(k)
        block = max(1, 2_000_000 // max(n, 1))
        for j in range(k):
            acc = 0.0
            for start in range(0, n, block):
                yi = y[start : start + block]
                yt = np.repeat(yi, n, axis=0)
                fp = np.tile(F[:, :, j], (yi.shape[0], 1))
                yt, fp = (yt[:, 0], fp[:, 0]) if t == 1 else (yt, fp)
                acc += pointwise_loss(loss, yt, fp).sum()
            out[j] = acc / n**2
    return out if stacked else float(out[0])


def summarize(acc, train_error, gamma):
    """Training error, Eq. 7, .632, .632+ and the split mean, per column.

    Parameters
    ----------
    acc : OOBAccumulator
    train_error, gamma : ndarray of shape (n_columns,)
        Training error (Eq. 6) and no-information error of the full fits.

    Returns
    -------
    dict of ndarray of shape (n_columns,)
        ``training_error``, ``bootstrap_loo_error`` (Eq. 7: per-point means
        over the splits that left the point out, then the mean over points
        that were left out at least once), ``error_632``, ``error_632plus``,
        ``split_mean_error`` (mean of per-split mean losses, what
        ``GridSearchCV`` reports), ``relative_overfitting_rate`` (R of
        Efron & Tibshirani) and ``no_information_error``.
    """
    train_error = np.asarray(train_error, dtype=float)
    gamma = np.asarray(gamma, dtype=float)
    err1 = acc.bootstrap_loo_error()
    e632 = (1 - W632) * train_error + W632 * err1
    # .632+ (Efron & Tibshirani 1997, Sect. 3): Err1' = min(Err1, gamma) and
    # the relative overfitting rate R' in [0, 1].
    err1p = np.minimum(err1, gamma)
    valid = (err1 > train_error) & (gamma > train_error)
    with np.errstate(invalid="ignore", divide="ignore"):
        R = np.where(valid, (err1p - train_error) / (gamma - train_error), 0.0)
    R = np.clip(R, 0.0, 1.0)
    # Eq. 32: .632 plus the relative-overfitting correction. With
    # Err1 <= gamma this equals (1 - w) err + w Err1, w = .632 / (1 - .368 R).
    e632p = e632 + (err1p - train_error) * (W632 * (1 - W632) * R) / (1 - (1 - W632) * R)
    split_mean = acc.split_mean_error()
    return {
        "training_error": train_error,
        "bootstrap_loo_error": err1,
        "error_632": e632,
        "error_632plus": e632p,
        "split_mean_error": split_mean,
        "relative_overfitting_rate": R,
        "no_information_error": gamma,
    }


def check_splits(cv, X, y=None, *, name="cv"):
    """Materialize ``cv`` into a list of ``(train, test)`` index arrays.

    ``cv`` is a splitter with a ``split(X, y)`` method or an iterable of
    ``(train, test)`` pairs. Every train and test set must be non-empty,
    hold valid indices and be disjoint (the test points are out of bag);
    otherwise a ``ValueError`` names ``name`` and the split.
    """
    n = X.shape[0] if hasattr(X, "shape") else len(X)
    if isinstance(cv, (str, bytes)) or not (hasattr(cv, "split") or hasattr(cv, "__iter__")):
        raise ValueError(
            f"{name} must be a splitter with a split method or an iterable of "
            f"(train, test) index pairs; got {cv!r}."
        )
    splits = cv.split(X, y) if hasattr(cv, "split") else cv
    out = []
    for k, pair in enumerate(splits):
        try:
            train, test = pair
        except (TypeError, ValueError):
            raise ValueError(f"{name}: split {k} is not a (train, test) pair.") from None
        train = np.asarray(train).reshape(-1)
        test = np.asarray(test).reshape(-1)
        if train.dtype == bool and train.size == n:
            train = np.flatnonzero(train)
        if test.dtype == bool and test.size == n:
            test = np.flatnonzero(test)
        for what, idx in (("training", train), ("test", test)):
            if idx.size == 0:
                raise ValueError(f"{name}: split {k} has an empty {what} set.")
            if not np.issubdtype(idx.dtype, np.integer) or idx.min() < 0 or idx.max() >= n:
                raise ValueError(
                    f"{name}: split {k} has {what} indices that are not integers in [0, {n})."
                )
        both = np.intersect1d(train, test)
        if both.size:
            raise ValueError(
                f"{name}: split {k} has {both.size} indices in both its training and its "
                f"test set (e.g. {int(both[0])}); the bootstrap error estimates need "
                "out-of-bag test points, which the fit has not seen."
            )
        out.append((train, test))
    if not out:
        raise ValueError(f"{name} yielded no splits.")
    return out


def losses_per_column(loss, y, F):
    """Per-sample losses for a stack of predictions.

    ``y`` has shape ``(n, t)``, ``F`` shape ``(n, R, t)``; returns ``(n, R)``
    (built-in losses averaged over targets, callables called per column
    with 1-D arrays when ``t == 1``).
    """
    if isinstance(loss, str):
        fn = resolve_loss(loss)
        return fn(y[:, None, :], F).mean(axis=2)
    out = np.empty(F.shape[:2])
    for r in range(F.shape[1]):
        yt, fr = (y[:, 0], F[:, r, 0]) if y.shape[1] == 1 else (y, F[:, r, :])
        out[:, r] = pointwise_loss(loss, yt, fr)
    return out


def positive_splits(splits, positive):
    """``splits`` of all samples as splits of those with positive weight.

    A zero weight removes the sample (as in scikit-learn): it leaves every
    training and test set, and the indices are renumbered among the kept
    samples. A split left without test samples is a ``ValueError`` naming it.
    The one definition for :class:`~skrbf.ThinPlateSplineCV` and
    :class:`~skrbf.model_selection.BootstrapLOOSearchCV`.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf._core._bootstrap import positive_splits
    >>> positive = np.array([True, False, True, True])
    >>> positive_splits([(np.array([0, 1, 1]), np.array([2, 3]))], positive)
    [(array([0]), array([1, 2]))]
    """
    if positive.all():
        return splits
    new = np.cumsum(positive) - 1
    out = []
    for k, (train, test) in enumerate(splits):
        train, test = new[train[positive[train]]], new[test[positive[test]]]
        if test.size == 0 or train.size == 0:
            what = "test" if test.size == 0 else "training"
            raise ValueError(
                f"cv: split {k} has no {what} sample with positive weight (a zero "
                "weight removes the sample)."
            )
        out.append((train, test))
    return out
