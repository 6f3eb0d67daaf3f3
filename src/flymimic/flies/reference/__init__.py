"""The reference fly: a switching policy on the perceptual values with an exact likelihood (the
forward algorithm), and demonstrations simulated from it.

Imports ``flies.world``.
"""
