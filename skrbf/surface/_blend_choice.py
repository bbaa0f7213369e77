"""``blend="held_out"``: blend or not, chosen by the error of held-out points.

:class:`~._local.LocalTPSSmoother` has two candidate smoothings of one
cloud: the unblended one (``blend=False`` with ``n_neighbors``: each point
projected onto its own fit) and the blended one (``blend=True,
blend_power="auto"`` with ``round(0.6 * n_neighbors)`` neighbors: every fit
evaluated at all of its members, the estimates combined with
partition-of-unity weights). Which is better depends on the cloud (measured
in :ref:`surface_benchmark`), and their own criteria cannot decide it: the
blended leave-one-out error leaves a point out of the fits but not out of
the neighborhoods and frames, so it favors the smaller blended
neighborhoods at every noise level, rightly or not.

Held-out points decide instead (:mod:`._held_out`): a random part of the
distinct points (``HELD_OUT_FRACTION``, drawn from ``random_state``) is left
out of everything; each candidate, with ``0.9`` times its neighbors (the
same extent at the kept density), is fitted to the others, and each
held-out point's distance to the blended surface of those fits is measured
along one reference direction per point (the PCA normal of its
``n_neighbors`` nearest kept points, the same for both candidates). The
candidate with the smaller root-mean-square distance over the points that
both cover (each distance clipped at ``CLIP`` robust standard deviations,
so that gross outliers among the held-out points do not decide) is fitted
to all points and kept. No ground truth enters; the
cost is the two fits to the kept points (side by side, one thread each,
when there are two threads) and the chosen one to all.
"""

import numpy as np
from sklearn.base import clone

from .._core._fit import normalize
from .._core._kernel import ordered_map
from ._held_out import (
    HELD_OUT_FRACTION,
    held_out_lengths,
    held_out_split,
    reference_directions,
)

__all__ = [
    "CLIP",
    "blend_candidates",
    "blend_held_out_lengths",
    "clipped_rms",
    "fit_blend_held_out",
]


def blend_candidates(smoother):
    """``{False: params, True: params}``: the two settings ``blend="held_out"`` compares.

    The parameters to set on a clone of ``smoother``: ``blend=False``
    (``n_neighbors`` as given) and ``blend=True, blend_power="auto"`` with
    ``round(0.6 * n_neighbors)`` neighbors (as ``blend="auto"``'s blended
    branch).
    """
    from ._local import _AUTO_BLEND_POWER, _auto_blend_neighbors

    return {
        False: {"blend": False},
        True: {
            "blend": True,
            "blend_power": _AUTO_BLEND_POWER,
            "n_neighbors": _auto_blend_neighbors(smoother.n_neighbors),
        },
    }


def blend_held_out_lengths(smoother, X, fraction=HELD_OUT_FRACTION, candidates=None):
    """Each candidate's held-out distances: ``({False: lengths, True: lengths}, both)``.

    ``round(fraction * n)`` distinct points of ``X`` are held out (drawn
    from ``smoother.random_state``); each candidate of
    :func:`blend_candidates`, with ``round(0.9 k)`` neighbors (at most the
    kept points, at least 5, or 10 for ``degree=2``), is fitted to the
    others, and ``lengths`` ``(m,)`` are the held-out points' distances
    to the blended surface of its fits along the reference directions
    (:func:`~._held_out.held_out_lengths`, world units); ``both`` ``(m,)``:
    the points that both candidates' patches cover. ``candidates``: other
    ``{key: params}`` to compare the same way (``None``: those of
    :func:`blend_candidates`).
    """
    from ._local import _DEGREE2_MIN_NEIGHBORS, MIN_NEIGHBORS, _distinct_points

    Xd = _distinct_points(X)[0]
    held = held_out_split(Xd.shape[0], fraction, smoother.random_state)
    n_kept = Xd.shape[0] - int(held.sum())
    fewest = _DEGREE2_MIN_NEIGHBORS if smoother.degree == 2 else MIN_NEIGHBORS
    if n_kept < fewest:
        raise ValueError(
            f"blend='held_out' holds out {held.sum()} of the {Xd.shape[0]} distinct points; "
            f"the {n_kept} others are too few for the candidates' fits ({fewest} neighbors "
            f"at the least with degree={smoother.degree!r}); use blend=True or False."
        )
    # PCA normals do not change under a shift and an isotropic scale; in
    # normalized coordinates the k-d tree's distances cannot overflow
    Xn = normalize(Xd).apply(Xd)
    direction = reference_directions(Xn[~held], Xn[held], smoother.n_neighbors)
    lengths, both = {}, np.ones(int(held.sum()), dtype=bool)
    if candidates is None:
        candidates = blend_candidates(smoother)

    def work(item):
        blend, params = item
        k = params.get("n_neighbors", smoother.n_neighbors)
        # the same extent at the kept density, within what the kept points and
        # the degree allow
        kk = min(n_kept, max(fewest, round(k * (1.0 - fraction))))
        sub = clone(smoother).set_params(**{**params, "n_neighbors": kk})
        sub._keep_fits = True  # its fits kept for held_out_lengths: not made twice
        return blend, held_out_lengths(sub.fit(Xd[~held]), Xd[held], direction)

    # the candidates side by side, one thread each (each fit then on one
    # thread, BLAS too: ordered_map); the same fits on any number of threads
    for blend, (values, covered) in ordered_map(work, list(candidates.items())):
        lengths[blend] = values
        both &= covered
    if not both.any():
        raise ValueError("no held-out point lies within a fitted patch of both candidates.")
    return lengths, both


#: Held-out distances are clipped at this many robust standard deviations
#: (``1.4826`` times the median distance of both candidates) before they are
#: squared: gross outliers among the held-out points, far from both
#: surfaces, would otherwise decide the comparison.
CLIP = 3.0


def clipped_rms(lengths):
    """``{key: score}``: root-mean-square of each ``lengths[key]`` clipped at a common bound.

    The bound is :data:`CLIP` times ``1.4826 * median`` of all the lengths
    pooled (the same for every key, so the comparison stays paired); the
    mean is computed in units of the bound (no overflow). An all-zero
    input scores 0.
    """
    pooled = np.concatenate(list(lengths.values()))
    bound = CLIP * 1.4826 * float(np.median(pooled))
    if bound == 0.0:
        bound = float(pooled.max())
    if bound == 0.0:
        return dict.fromkeys(lengths, 0.0)
    return {
        key: float(bound * np.sqrt(np.mean(np.minimum(v / bound, 1.0) ** 2)))
        for key, v in lengths.items()
    }


def fit_blend_held_out(smoother, X, fraction=HELD_OUT_FRACTION):
    """The candidate with the smaller held-out error, fitted to all of ``X``.

    Returns ``(fitted, scores)``: the fitted clone and ``{False: score,
    True: score}``, each candidate's root-mean-square held-out distance over
    the points both cover, each distance clipped at :data:`CLIP` robust
    standard deviations (:func:`clipped_rms`; world units). A tie keeps
    ``blend=False``.
    """
    lengths, both = blend_held_out_lengths(smoother, X, fraction)
    scores = clipped_rms({blend: v[both] for blend, v in lengths.items()})
    blend = scores[True] < scores[False]
    smoother._log(
        f"held-out error: {scores[False]:.6g} unblended, {scores[True]:.6g} blended: blend={blend}"
    )
    params = blend_candidates(smoother)[blend]
    return clone(smoother).set_params(**params).fit(X), scores
