"""The paper's comparison end to end: the profiles and models, their training, the one
evaluation of ``flies.eval`` for every model and the reference fly, and the report.

Imports every other flies subpackage, ``flymimic.nn`` and ``flymimic.train``.
"""
