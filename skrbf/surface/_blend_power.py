"""The power of the blending weights of ``LocalTPSSmoother(blend=True)``.

Blending combines the estimates of every local fit that holds a point with
partition-of-unity weights ``w(q)``, ``q`` the point's tangent-plane distance
from the fit's own point over the fit's largest. The core's weight
(:func:`~skrbf._core._blend.patch_weight`, ``"quartic"``) is ``(1 -
q**2)**2``; ``blend_power`` generalizes it to ``(1 - q**2)**p``, the quartic
weight raised to ``p / 2`` (one definition of the weight, one exponent). A
smaller ``p`` weighs the fits that hold a point more evenly (more of them
count, the estimate averages more fits), a larger one favors the fits
centred near it. Measured on the noisy bunny in :ref:`surface_benchmark`.
"""

from numbers import Real

import numpy as np

__all__ = ["blend_power_weights"]

#: The power of the core's quartic weight ``(1 - q**2)**2``.
QUARTIC_POWER = 2.0

#: The candidates of ``blend_power="auto"`` (the reference power first).
AUTO_POWERS = (QUARTIC_POWER, 1.0, 0.5)


def blend_power_weights(quartic, power):
    """``quartic ** (power / 2)``: the weights ``(1 - q**2)**power``.

    Parameters
    ----------
    quartic : ndarray
        Quartic weights ``(1 - q**2)**2`` (0 outside the patch, where the
        result stays 0).
    power : float
        Positive.

    Returns
    -------
    ndarray of the shape of ``quartic``; ``quartic`` itself for ``power == 2``.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf.surface._blend_power import blend_power_weights
    >>> blend_power_weights(np.array([1.0, 0.25, 0.0]), 1.0).tolist()
    [1.0, 0.5, 0.0]
    """
    if not isinstance(power, Real) or not power > 0:
        raise ValueError(f"blend_power must be a positive number; got {power!r}.")
    if power == QUARTIC_POWER:
        return quartic
    return np.power(quartic, power / QUARTIC_POWER)


def check_blend_powers(blend_power):
    """``blend_power`` as a tuple of distinct positive floats, in the given order.

    ``"auto"``: :data:`AUTO_POWERS`.

    Raises ``TypeError`` for a non-numeric entry and ``ValueError`` for an
    empty or nested list or a power that is not positive and finite.
    """
    if isinstance(blend_power, str) and blend_power == "auto":
        return AUTO_POWERS
    array = np.asarray(blend_power, dtype=object)
    if array.ndim > 1:
        raise ValueError(
            f"blend_power must be one number or a flat list of numbers; got {blend_power!r}."
        )
    values = list(np.atleast_1d(array))
    if not values:
        raise ValueError("blend_power must hold at least one power; got none.")
    out = []
    for v in values:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, Real):
            raise TypeError(f"blend_power must hold numbers; got {v!r} in {blend_power!r}.")
        if not (np.isfinite(v) and v > 0):
            raise ValueError(
                f"blend_power must hold positive finite numbers; got {v!r} in {blend_power!r}."
            )
        if float(v) not in out:
            out.append(float(v))
    return tuple(out)


def with_blend_totals(frames, data_points, weights):
    """``frames`` with ``blend_total`` the sums of ``weights(local)`` ``(p, k)``.

    The totals that ``build_frames(..., member_weights=weights)`` gives, bit
    for bit: for frames of ``data_points`` themselves (a first pass) from
    the PCA-centred coordinates (:func:`~._frames.frame_blend_totals`),
    otherwise from the data in the frames, in the same chunks and order of
    sums (the weights depend on the members' tangent-plane distances only,
    not on the frames' orientation).
    """
    from ._frames import FRAME_CHUNK, frame_blend_totals, local_rows

    if frames.neighborhoods.points is data_points:
        return frames._replace(blend_total=frame_blend_totals(frames, data_points, weights))
    n = frames.radius.size
    total = np.zeros(n)
    for start in range(0, n, FRAME_CHUNK):
        rows = np.arange(start, min(start + FRAME_CHUNK, n))
        idx, local = local_rows(frames, data_points, rows)
        total += np.bincount(idx.reshape(-1), weights=weights(local).reshape(-1), minlength=n)
    return frames._replace(blend_total=total)


def auto_blend_power(selection, settings, data_points):
    """``blend_power="auto"``: the first pass's choice among :data:`AUTO_POWERS`, or 2.

    ``selection``: the first pass's blended selection over the candidates
    (with its ``blend_alternatives``). The noise standard deviation is
    estimated from the best score at the reference power 2 (so that the
    passes are decided as for ``blend_power=2``); at most
    ``_AUTO_NOISE_TO_SPACING`` mean nearest-neighbor distances (one pass,
    reliable frames) the criterion's choice is kept; above, where the
    criterion favors the smaller powers wrongly, the power-2 choice is
    kept and the later passes blend with power 2 only. Returns
    ``(selection, settings)``.
    """
    from .._core._spacing import mean_nn_distance
    from ._local import _AUTO_NOISE_TO_SPACING, _noise_estimate, _pooled_selection

    best, curves, training = selection.blend_alternatives[QUARTIC_POWER]
    noise = _noise_estimate(best[0], settings.criterion)
    if noise <= _AUTO_NOISE_TO_SPACING * mean_nn_distance(data_points):
        return selection, settings
    settings.log(f"noise estimate {noise:.4g} above the threshold: blend_power 2")
    n = selection.rho.size
    ref = _pooled_selection(best, n, curves, training, settings, "blended pooled choice")
    ref = ref._replace(blend_power=QUARTIC_POWER, blend_alternatives=selection.blend_alternatives)
    return ref, settings._replace(blend_powers=(QUARTIC_POWER,))
