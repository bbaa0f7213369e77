"""``neighbor_selection="auto"``: the criterion at low noise, held-out points at high noise.

The two comparisons of neighborhood sizes of
:class:`~._local.LocalTPSSmoother` fail in opposite regimes (measured on the
noisy bunny in :ref:`surface_benchmark`):

- the smoother's own criterion (:mod:`._neighbor_sizes`) leaves a point out
  of the fits but not out of the neighborhoods and PCA frames; once the
  noise is comparable to the point spacing those lie on the point's side of
  the surface and predict it too well, the more so the smaller they are,
  so it chooses sizes too small (30 neighbors at 2 h on the bunny);
- held-out points (:mod:`._held_out`) have no such bias, but at low noise a
  point that no fit contains is harder to predict near ears and creases
  than smoothing a point that the fits hold, so they choose sizes too small
  there (20 at 0.25 h).

``"auto"`` fits every size to all points and compares them by the
criterion; when the noise standard deviation estimated by the chosen fit
(``noise_estimate_``) exceeds the threshold at which ``n_passes="auto"``
refines the frames (PCA frames degrade, which is also where the criterion's
bias sets in), the sizes are compared again by the held-out error, and the
fit of the size it prefers, already made, is kept. No ground truth enters.
"""

import numpy as np

from .._core._spacing import mean_nn_distance
from ._held_out import held_out_scores
from ._neighbor_sizes import fit_neighbor_sizes

__all__ = ["fit_neighbor_sizes_auto"]


def fit_neighbor_sizes_auto(smoother, X, sizes, fraction):
    """Fit a clone of ``smoother`` per size; keep the criterion's or the held-out choice.

    Returns ``(best, scores, how)``: the fitted clone of the chosen size,
    the scores of every size in the order of ``sizes`` (the criterion's,
    world units, or the held-out errors when those decided) and ``how``,
    ``"criterion"`` or ``"held_out"``. Ties go to the smaller size.
    """
    from ._local import _AUTO_NOISE_TO_SPACING, _distinct_points

    chosen, crit, fitted = fit_neighbor_sizes(smoother, X, sizes, keep_all=True)
    noise = chosen.noise_estimate_
    spacing = mean_nn_distance(_distinct_points(X)[0])
    if noise <= _AUTO_NOISE_TO_SPACING * spacing:
        return chosen, crit, "criterion"
    smoother._log(
        f"noise estimate {noise:.4g} > {_AUTO_NOISE_TO_SPACING} x spacing {spacing:.4g}: "
        "sizes compared by held-out points"
    )
    held = held_out_scores(smoother, X, sizes, fraction)
    return fitted[int(np.argmin(held))], held, "held_out"
