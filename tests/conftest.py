import pytest


@pytest.fixture(scope="session")
def ray_cluster():
    """One local Ray of two CPUs, started for the first test that asks for it and shared by
    every Ray test of the session (it takes seconds to start); skipped without Ray."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
