"""Renderer selection: a machine without the fallback renderer's extra gets one clear line."""

import sys

import pytest

from flymimic.drone.world.camera import CameraConfig
from flymimic.drone.world.renderer import make_renderer


def test_without_pybullet_the_fallback_renderer_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pybullet", None)  # import pybullet now fails
    with pytest.raises(RuntimeError, match=r"flymimic\[fallback-renderer\]"):
        make_renderer(CameraConfig(width=32, height=18), backend="tiny")
