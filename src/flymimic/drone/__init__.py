"""The drone task: a simulated fly-to-target world for the thesis's closed-loop experiments.

Scenes (``scene``), renderers (``render_gl``, fallback ``render_tiny``), quadrotor dynamics
(``dynamics``), the expert pilot (``expert``), recordings in the thesis layout
(``recording``), collection (``collect``), the closed-loop protocol (``protocol``) and a
Gymnasium environment registered here as ``flymimic/FlyToTarget-v0``.
"""

from __future__ import annotations

from flymimic.drone.gym_env import FlyToTargetEnv, register
from flymimic.drone.scene import available_scenes, load_scene
from flymimic.drone.world import FlyWorld, WorldConfig

register()

__all__ = ["FlyToTargetEnv", "FlyWorld", "WorldConfig", "available_scenes", "load_scene"]
