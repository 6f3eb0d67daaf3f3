"""Judging a fly policy: closed-loop continuation (the factored rollout), feature histograms and
their distances (Table 1), calibration of future positions, pictures of a dataset.

Imports ``flies.world``, ``flies.reference``, ``flies.data``, ``flymimic.nn`` and ``flymimic.train``.
"""
