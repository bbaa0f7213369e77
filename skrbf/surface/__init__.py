"""Point-cloud surface smoothing with local thin plate splines.

- :class:`LocalTPSSmoother` — per-point local TPS height fields with the
  smoothing parameter (and degree) chosen by bootstrap leave-one-out error,
  exact LOO or GCV, pooled over the cloud or per neighborhood.
- :func:`read_point_cloud`, :func:`write_point_cloud` — ``.xyz`` and
  ``.ply`` files (``.ply`` needs the optional ``plyfile`` package).
- :func:`distance_to_mesh` — point-to-triangle-mesh distances, to measure
  a smoothing against a clean surface.
"""

from ._io import read_point_cloud, write_point_cloud
from ._local import LocalTPSSmoother
from ._metrics import distance_to_mesh

__all__ = ["LocalTPSSmoother", "distance_to_mesh", "read_point_cloud", "write_point_cloud"]
