"""Flies data on disk: the real track formats (FlyTracker, JAABA/Ctrax trx), the HDF5 file of
training windows, and the training task that feeds the trainer.

Imports ``flies.world`` (perception and codec turn tracks into x_t, y_t) and ``flymimic.train``.
"""
