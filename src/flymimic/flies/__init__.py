"""The flies task: factored multi-agent imitation of fruit flies in a dish (the flies paper).

One subpackage per role; each may import only those listed before it (``tests/test_layering.py``
holds the rule):

- ``world``      the dish ζ: arena, state, egocentric perception, action codec, stepping
- ``reference``  the reference fly with an exact likelihood, and simulated demonstrations
- ``data``       track formats (FlyTracker, JAABA), training windows on disk, the training task
- ``policies``   actors: a trained model or the reference fly as the rollout sees a policy
- ``eval``       closed-loop continuation, histogram distances, likelihood against the floor,
                 calibration, the one evaluation pipeline, pictures
- ``benchmark``  the paper's comparison end to end, composed of the stages above
- ``cli``        ``flymimic flies ...``

Importing this package imports none of them.
"""
