"""``blend="bands"``: how to smooth, decided by the estimated noise in three bands.

:class:`~._local.LocalTPSSmoother` has three ways to decide between the
unblended smoothing (``blend=False``: each point projected onto its own fit)
and a blended one (every fit evaluated at all of its members, the estimates
combined with partition-of-unity weights); each is right in a different
range of noise (measured in :ref:`surface_benchmark`):

- the blended criterion (the exact leave-one-out error of the blended
  output) compares blended sizes well at low noise, but favors the smaller
  ones more and more as the noise grows toward the point spacing;
- held-out points (:mod:`._blend_choice`) pick right between the unblended
  and the blended candidate at high noise, but are biased toward the
  unblended one on smooth shapes at low noise;
- at the highest noise the unblended smoothing, whose passes before the
  last blend PCA planes (``refine="auto"``), is the better one.

``blend="bands"`` makes the first pass of ``blend=False`` (as ``blend="auto"``
does) and, from its noise estimate ``sigma`` over the mean nearest-neighbor
distance (the two thresholds the smoother already has:
``_AUTO_NOISE_TO_SPACING`` for ``n_passes="auto"`` and
``_PLANES_NOISE_TO_SPACING`` for ``refine="auto"``):

- ``"low"`` (at most 0.75): ``blend=True, blend_power="auto"`` with
  :func:`band_sizes` (``round(0.6 * n_neighbors)`` and ``n_neighbors``),
  the size with the smaller blended criterion kept (``neighbor_sizes``);
  when that is ``n_neighbors``, :func:`grown_size` (``2 * n_neighbors``)
  is fitted too and kept if its criterion is smaller still (smooth shapes
  gain from larger neighborhoods, where the criterion is reliable);
- ``"middle"`` (above 0.75, at most 1.1): ``blend="held_out"``'s choice;
- ``"high"`` (above 1.1): ``blend=False``, whose first pass that was.
"""

from sklearn.base import clone

__all__ = ["BANDS", "band_sizes", "fit_band", "grown_size"]

#: The bands, from low to high noise.
BANDS = ("low", "middle", "high")


def band_sizes(n_neighbors):
    """The blended sizes the low band compares: ``round(0.6 * k)`` and ``k``.

    Examples
    --------
    >>> from skrbf.surface._blend_bands import band_sizes
    >>> band_sizes(50)
    (30, 50)
    """
    from ._local import _auto_blend_neighbors

    return tuple(sorted({_auto_blend_neighbors(n_neighbors), int(n_neighbors)}))


def grown_size(n_neighbors):
    """The size the low band also tries when ``n_neighbors`` beats the smaller one.

    Examples
    --------
    >>> from skrbf.surface._blend_bands import grown_size
    >>> grown_size(50)
    100
    """
    return 2 * int(n_neighbors)


def fit_band(smoother, X, band):
    """The smoothing of ``band`` (``"low"`` or ``"middle"``), fitted to ``X``.

    Returns ``(fitted, scores)``: a fitted clone of ``smoother`` and, for
    ``"low"``, ``{size: blended criterion}`` of :func:`band_sizes` and,
    when ``n_neighbors`` had the smaller one and the cloud has at least
    :func:`grown_size` distinct points, of that size too (the smallest
    kept; ``fitted.neighbor_scores_``), for ``"middle"``
    ``{False: error, True: error}``, the held-out errors of
    :func:`~._blend_choice.fit_blend_held_out`. The fitted clone is that of
    the explicit setting: ``blend=True, blend_power="auto",
    neighbor_sizes=`` the sizes tried (low; each size's fit is that of
    its explicit setting, the blended criteria paired) and
    ``blend="held_out"`` (middle) give the same fit.
    """
    from ._blend_choice import fit_blend_held_out
    from ._local import _AUTO_BLEND_POWER, _distinct_points

    if band == "low":
        sub = clone(smoother).set_params(
            blend=True,
            blend_power=_AUTO_BLEND_POWER,
            neighbor_sizes=band_sizes(smoother.n_neighbors),
            neighbor_selection="criterion",
        )
        fitted = sub.fit(X)
        scores = dict(fitted.neighbor_scores_)
        k, big = int(smoother.n_neighbors), grown_size(smoother.n_neighbors)
        if fitted.n_neighbors_ != k or _distinct_points(X)[0].shape[0] < big:
            return fitted, scores
        grown = clone(sub).set_params(n_neighbors=big, neighbor_sizes=None).fit(X)
        scores[big] = float(grown.pass_scores_[-1])
        smoother._log(f"n_neighbors={big}: criterion {scores[big]:.6g}")
        if scores[big] < scores[k]:
            fitted = grown
            fitted.n_neighbors_ = big
            fitted.neighbor_selection_ = "criterion"
        fitted.neighbor_scores_ = scores
        return fitted, scores
    if band == "middle":
        return fit_blend_held_out(smoother, X)
    raise ValueError(f"band must be 'low' or 'middle'; got {band!r}.")
