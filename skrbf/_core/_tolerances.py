"""Numerical tolerances of skrbf, each defined once.

Every threshold that decides "numerically singular", "ill-conditioned",
"not unisolvent" or "rho is beyond every eigenvalue" lives here, so that the
regressor, the path engine, the cross-validated search, the surface smoother
and the command line agree on it. Plain numpy; imports nothing from skrbf.

Names to import
---------------
``singular_tolerance(k, top)``
    Eigenvalues of a symmetric positive semi-definite matrix of order ``k``
    at or below this are numerically zero, when ``top`` is its largest
    eigenvalue in magnitude; and a reciprocal condition number at or below
    ``singular_tolerance(k)`` means numerically singular.
``RCOND_WARN``
    Below this estimated reciprocal condition number a fit warns with a
    :class:`~skrbf.exceptions.ConditioningWarning` (it is also the level
    below which a warning can have been emitted at all).
``UNISOLVENT_RTOL``
    The points do not determine the polynomial part when the smallest
    singular value of the polynomial matrix is at or below this times the
    largest.
``rho_is_polynomial_limit(rho, top)``
    ``rho`` is so large against the largest eigenvalue ``top`` of the
    projected kernel that ``G + rho I`` equals ``rho I`` in floating point:
    the fit is then the weighted least-squares polynomial.
``TINY_SQDIST``
    Squared distances are clipped to this before ``log`` in the kernel.
"""

import numpy as np

__all__ = [
    "EPS",
    "RCOND_WARN",
    "TINY",
    "TINY_SQDIST",
    "UNISOLVENT_RTOL",
    "rho_is_polynomial_limit",
    "singular_tolerance",
]

#: Machine epsilon of float64.
EPS = float(np.finfo(float).eps)
#: Smallest positive normal float64.
TINY = float(np.finfo(float).tiny)

#: Below this estimated reciprocal condition number (1-norm) a fit warns.
#: Between ``singular_tolerance(k)`` (about ``k * 2.2e-16``) and this value
#: the Cholesky solution is used but trusted to fewer than ~4 digits.
RCOND_WARN = 1e-12

#: Relative singular-value threshold of the unisolvence check (the points
#: determine a polynomial of the degree).
UNISOLVENT_RTOL = 1e-10

#: Squared distances are clipped to this before the logarithm of the kernel,
#: so that ``phi(0) = 0`` to within 1e-297.
TINY_SQDIST = 1e-300


def singular_tolerance(k, top=1.0):
    """Rounding level of a symmetric system of order ``k``: ``k * eps * top``.

    Parameters
    ----------
    k : int
        Order of the system.
    top : float or ndarray, default=1.0
        Largest eigenvalue in magnitude (per problem for a batch; pass
        ``keepdims`` arrays to broadcast). With the default the result is the
        reciprocal condition number at or below which the system is
        numerically singular.

    Returns
    -------
    float or ndarray
        Eigenvalues at or below this are numerically zero.
    """
    return k * EPS * np.maximum(top, TINY)


def rho_is_polynomial_limit(rho, top):
    """Whether ``G + rho I`` is ``rho I`` to rounding (``rho >= top / eps``).

    ``top`` bounds the largest eigenvalue of ``G`` (a norm of it). Beyond this
    ``rho`` every further increase changes the fit by less than rounding: the
    spline part vanishes and the fit is the weighted least-squares
    polynomial. ``rho = inf`` is always in the limit.
    """
    return bool(rho * EPS >= top) or not np.isfinite(rho)
