import pytest

from flymimic.drone.world.camera import CameraConfig
from flymimic.drone.world.renderer import make_renderer


@pytest.fixture(scope="session")
def gl_renderer():
    """One GL renderer for the session (EGL contexts are slow to make); skips without EGL."""
    try:
        r = make_renderer(CameraConfig(), "gl")
    except RuntimeError as err:
        pytest.skip(f"no EGL: {err}")
    yield r
    r.close()
