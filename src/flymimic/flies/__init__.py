"""The flies task: the dish world ζ, egocentric perception, the action codec, the reference
fly with its exact likelihood, datasets and the real Fly-vs-Fly / JAABA track formats."""

from __future__ import annotations

from flymimic.flies.arena import Arena
from flymimic.flies.codec import ACTION_NAMES, apply_actions, encode_actions
from flymimic.flies.perception import PERCEPTION_NAMES, perceive
from flymimic.flies.state import STATE_FIELDS, FlyState
from flymimic.flies.world import FlyWorld

__all__ = [
    "ACTION_NAMES",
    "PERCEPTION_NAMES",
    "STATE_FIELDS",
    "Arena",
    "FlyState",
    "FlyWorld",
    "apply_actions",
    "encode_actions",
    "perceive",
]
