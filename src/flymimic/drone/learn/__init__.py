"""Learning a drone policy: demonstration collection, closed-loop synthetic sequences
(Algorithm 1), the training task, Algorithm 2 (train, fine-tune, keep the best seed) and DAgger.

Imports everything of the drone below it, ``flymimic.train`` and ``flymimic.nn``.
"""
