"""Test configuration: a reproducible hypothesis profile for CI, a Dask cluster."""

import logging
import os
import warnings

import pytest
from hypothesis import settings

# In CI (CI=true) property tests draw the same examples on every run, so a
# submission's result does not depend on luck; locally they explore afresh.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(scope="module")
def client():
    """A two-worker ``distributed.LocalCluster`` of processes, closed after the module.

    Skips the test when the optional ``dask`` extra is absent.
    """
    distributed = pytest.importorskip("distributed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. "Port 8787 is already in use"
        cluster = distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    client = distributed.Client(cluster)
    # Under load the workers may register after the client connects; joblib's
    # Dask backend would then see no cores and run the tasks in this process.
    client.wait_for_workers(2, timeout=120)
    try:
        yield client
    finally:
        client.close()
        cluster.close()
