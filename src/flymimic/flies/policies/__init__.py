"""Fly policies as the closed-loop runner sees them: the :class:`~.actor.Actor` interface
(seed on the data, act on perceptions, score actions), actors around a trained ``flymimic.nn``
model (VRNN-PI, the stochastic RNN, a zoo model with a Gaussian head) and the reference fly as
an actor, and the choice of actor from a run folder or a dataset's meta.

Imports ``flies.world``, ``flies.reference``, ``flies.data``, ``flymimic.nn`` and
``flymimic.train``; never ``flies.eval``: the runners take an actor, actors know no runner.
"""
