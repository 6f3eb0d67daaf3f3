"""The dish world ζ: the arena, the state of every fly, egocentric perception (the 151 values),
the action codec and the stepping of B arenas x F flies; a PettingZoo environment over it; and
the recording of aligned tracks as plain arrays.

Imports numpy and ``flymimic.common`` only.
"""
