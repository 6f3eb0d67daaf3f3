"""Runners that take a policy and return metrics: the closed-loop protocol (Tables 5.1, 5.2), the
open-loop agreement, the perturbation stress test, VisualBackProp saliency, seed selection in
a validation scene, flight videos, and the protocol as a Gymnasium environment.

Imports ``drone.world``, ``drone.data``, ``drone.policies``; nothing of ``drone.learn``.
"""
