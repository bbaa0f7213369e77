"""skrbf: thin plate spline smoothing with the smoothing parameter chosen by
the bootstrap leave-one-out error (Liew, Ramli & Majid, 2016), for
scikit-learn.

Public API
----------
ThinPlateSplineRegressor
    The smoothing spline of the paper's Eq. 5, a scikit-learn regressor.
ThinPlateSplineCV
    Chooses rho along a whole path: bootstrap leave-one-out (Eq. 7), .632,
    .632+, exact leave-one-out and GCV from one decomposition per fit.
h_rho_grid
    The paper's rho grid from the mean nearest-neighbour distance h.
PartitionOfUnityTPSRegressor, PartitionOfUnityTPSCV
    Local exact splines on overlapping patches, blended with smooth
    partition-of-unity weights (large N with fine detail); the CV form
    chooses rho by criteria of the blended surface.

Subpackages: :mod:`skrbf.model_selection` (splitter, error estimators,
search), :mod:`skrbf.datasets` (the Stanford bunny, Franke's function).
"""

import importlib as _importlib

__version__ = "0.1.0"

#: The public names and the private modules that define them, imported on
#: first use (PEP 562): ``import skrbf`` alone, as the ``skrbf`` command
#: does, does not import scikit-learn and SciPy, so the command starts (and
#: answers ``--help``, or Ctrl-C) at once.
_LAZY = {
    "ThinPlateSplineRegressor": "._tps",
    "ThinPlateSplineCV": "._tps_cv",
    "h_rho_grid": "._tps_cv",
    "PartitionOfUnityTPSRegressor": "._pou",
    "PartitionOfUnityTPSCV": "._pou",
}

__all__ = ["ThinPlateSplineCV", "ThinPlateSplineRegressor", "__version__", "h_rho_grid"]
__all__ += ["PartitionOfUnityTPSCV", "PartitionOfUnityTPSRegressor"]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(_importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value  # later look-ups are plain attributes
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_LAZY})
