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

from ._pou import PartitionOfUnityTPSCV, PartitionOfUnityTPSRegressor
from ._tps import ThinPlateSplineRegressor
from ._tps_cv import ThinPlateSplineCV, h_rho_grid

__version__ = "0.1.0"

__all__ = ["ThinPlateSplineCV", "ThinPlateSplineRegressor", "__version__", "h_rho_grid"]
__all__ += ["PartitionOfUnityTPSCV", "PartitionOfUnityTPSRegressor"]
