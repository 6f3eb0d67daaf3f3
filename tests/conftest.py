import os

import pytest


def pytest_collection_modifyitems(items):
    """A test that starts Ray is slow: the cluster alone takes seconds to come up."""
    for item in items:
        if "ray_cluster" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def ray_cluster():
    """One local Ray of two CPUs, started for the first test that asks for it and shared by
    every Ray test of the session (it takes seconds to start); skipped without Ray."""
    ray = pytest.importorskip("ray")
    # Ray gives its raylet 30 s to register; a loaded 2-core machine can take longer
    os.environ.setdefault("RAY_raylet_start_wait_time_s", "180")
    # address="local": a Ray of its own, never one another process started on this machine
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
