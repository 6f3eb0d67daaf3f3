"""What flies the drone: the policy interface the closed-loop runner needs, the expert pilot, a
learned pixel policy (CNN head + sequence model) and ensembles of them.

Imports ``drone.world``, ``drone.data``, ``flymimic.nn`` and ``flymimic.train`` (to load runs).
"""
