"""Data sets and noise for testing and benchmarking thin plate spline smoothing.

This subpackage stands apart from the rest of skrbf: it depends only on
NumPy, SciPy and scikit-learn's utilities, never on skrbf's estimators.

Public API
----------
load_bunny
    The Stanford bunny mesh (The Stanford 3D Scanning Repository), shipped
    with skrbf.
franke
    Franke's bivariate test function.
make_franke
    Franke's function sampled at uniform random points of the unit square,
    with optional Gaussian noise.
mean_nn_distance
    The mean nearest-neighbour distance ``h`` of a point set.
add_noise
    Gaussian noise of standard deviation ``level * h`` on every coordinate.
classic_function, make_classic
    The classic truth-known test functions of Franke (1979) / Renka & Brown
    (1999), a 1-D curve and a 3-D Franke function, and a sampler with
    Gaussian or heavy-tailed noise at uniform or clustered sites.
make_surface_cloud
    Points on a sphere, a torus or a spherical cap (a surface with a
    boundary), uniform or of uneven density, with the exact distance to the
    surface.
"""

from ._bunny import load_bunny
from ._franke import franke, make_franke
from ._noise import add_noise, mean_nn_distance
from ._shapes import make_surface_cloud
from ._test_functions import classic_function, make_classic

__all__ = [
    "add_noise",
    "classic_function",
    "franke",
    "load_bunny",
    "make_classic",
    "make_franke",
    "make_surface_cloud",
    "mean_nn_distance",
]
