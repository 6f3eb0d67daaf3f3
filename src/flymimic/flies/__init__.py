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


def parallel_env(**kwargs):
    """The dish world as a PettingZoo ``ParallelEnv`` (PettingZoo's constructor convention):
    ``flymimic.flies.parallel_env(n_flies=2, max_steps=1000)``; keywords as
    :class:`flymimic.flies.world.env.FlyParallelEnv`."""
    from flymimic.flies.world.env import FlyParallelEnv

    return FlyParallelEnv(**kwargs)
