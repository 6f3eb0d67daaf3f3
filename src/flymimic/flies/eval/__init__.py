"""Judging a fly policy: closed-loop continuation (the factored rollout), feature histograms and
their distances (Table 1), held-out likelihood against the reference floor, calibration of
future positions, the one evaluation pipeline over all of them, and pictures.

Imports ``flies.world``, ``flies.reference``, ``flies.data``, ``flies.policies``,
``flymimic.nn`` and ``flymimic.train``. Takes an actor, never reaches into a model.
"""
