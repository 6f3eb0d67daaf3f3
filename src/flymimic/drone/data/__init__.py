"""Files and arrays: recordings in the thesis's on-disk layout and per-sequence photometric
augmentation.

Imports no simulator (no renderer, no gymnasium): a recording loads without them.
"""
