"""The package itself: what ``import skrbf`` loads, and its public names."""

import subprocess
import sys

import pytest

import skrbf


def test_import_skrbf_is_light_and_its_names_resolve():
    # `import skrbf` (as the skrbf command does first) imports neither
    # scikit-learn nor SciPy: the public names are imported on first use
    code = (
        "import sys, skrbf, skrbf.cli; "
        "print(sorted(m for m in ('sklearn', 'scipy', 'numpy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    from skrbf._pou import PartitionOfUnityTPSCV, PartitionOfUnityTPSRegressor
    from skrbf._tps import ThinPlateSplineRegressor
    from skrbf._tps_cv import ThinPlateSplineCV, h_rho_grid

    same = [PartitionOfUnityTPSCV, PartitionOfUnityTPSRegressor, ThinPlateSplineRegressor]
    same += [ThinPlateSplineCV, h_rho_grid]
    for obj in same:
        assert getattr(skrbf, obj.__name__) is obj
    assert set(skrbf.__all__) - {"__version__"} <= set(dir(skrbf))
    with pytest.raises(AttributeError, match="has no attribute 'ThinPlateSpline'"):
        skrbf.ThinPlateSpline  # noqa: B018
