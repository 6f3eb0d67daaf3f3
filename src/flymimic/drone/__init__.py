"""The drone task: a quadrotor flies to a target from camera frames (the thesis, chapters 4-5).

One subpackage per role; each may import only those listed before it (``tests/test_layering.py``
holds the rule):

- ``world``     scenes, geometry, renderers, camera, quadrotor dynamics: the simulator
- ``data``      recordings in the thesis's layout and photometric augmentation; no simulator
- ``policies``  what flies: the policy interface, the expert pilot, learned pixel policies
- ``eval``      closed-loop protocol, open-loop agreement, stress test, saliency, selection
- ``learn``     demonstrations, Algorithm 1 (synthetic sequences), Algorithm 2, DAgger
- ``benchmark`` chapter 5 end to end, composed of the stages above
- ``cli``       ``flymimic drone ...``

Importing this package imports none of them.
"""
