"""The simulated world: scenes as data, primitive geometry, renderers (EGL, pybullet fallback),
the gimbal camera and velocity-controlled quadrotor dynamics.

Imports numpy, the renderers and ``flymimic.common``; nothing of learning or evaluation.
"""
