"""The neighborhood size of :class:`~._local.LocalTPSSmoother` chosen by its criterion.

``LocalTPSSmoother(neighbor_sizes=(k1, k2, ...))`` fits one smoother per
candidate ``n_neighbors`` and keeps the one whose selection criterion (the
kept pass's score, in world units) is the smallest: the same criterion that
chooses rho and the degree, so no ground truth enters. With
``blend=True`` the scores are the exact leave-one-out errors of the
blended outputs at the same evaluation points (the points are drawn from
``random_state`` in the same way for every size), so the comparison is
paired.
"""

from numbers import Integral

import numpy as np
from sklearn.base import clone

__all__ = ["check_neighbor_sizes", "fit_neighbor_sizes"]


def check_neighbor_sizes(sizes, n_points):
    """The candidate sizes as a sorted tuple of distinct ints in ``[4, n_points]``.

    Raises ``TypeError`` for a non-integer entry and ``ValueError`` for an
    empty list, a size below 4 or one above the number of points.
    """
    values = list(np.atleast_1d(np.asarray(sizes, dtype=object)).ravel())
    if not values:
        raise ValueError("neighbor_sizes must hold at least one neighborhood size; got none.")
    for v in values:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, Integral):
            raise TypeError(f"neighbor_sizes must hold integers; got {v!r} in {sizes!r}.")
    from ._local import MIN_NEIGHBORS

    out = tuple(sorted({int(v) for v in values}))
    if out[0] < MIN_NEIGHBORS:
        raise ValueError(
            f"neighbor_sizes must be at least {MIN_NEIGHBORS}; got {out[0]} in {sizes!r}."
        )
    if out[-1] > n_points:
        raise ValueError(
            f"neighbor_sizes={sizes!r} holds {out[-1]}, more than the {n_points} points."
        )
    return out


def fit_neighbor_sizes(smoother, X, sizes, *, keep_all=False):
    """Fit a clone of ``smoother`` per size; the best and every size's score.

    Returns ``(best, scores)``: the fitted clone with the smallest last
    pass score (``pass_scores_[-1]``; ties go to the smaller size) and
    ``scores`` ``(len(sizes),)``, in the order of ``sizes``; with
    ``keep_all``, ``(best, scores, fits)``, ``fits`` every size's fitted
    clone in the order of ``sizes`` (otherwise only the best is kept).
    Without ``keep_all`` the last pass's fits (which do not enter its
    score) are made for the best size only: the other sizes stop after
    their last choice of rho and degree, and the best is then finished,
    the same fit as without stopping.
    """
    best, scores, fits = None, [], []
    for k in sizes:
        sub = clone(smoother).set_params(n_neighbors=k, neighbor_sizes=None)
        sub._defer_final = not keep_all  # honored by a fit of passes (not a blend choice)
        fitted = sub.fit(X)
        score = float(fitted.pass_scores_[-1])
        scores.append(score)
        smoother._log(f"n_neighbors={k}: criterion {score:.6g}")
        if keep_all:
            fits.append(fitted)
        if best is None or score < best[0]:
            best = (score, fitted)
    if keep_all:
        return best[1], np.asarray(scores), fits
    finish = getattr(best[1], "_finish_fit", None)
    return (finish() if finish is not None else best[1]), np.asarray(scores)
