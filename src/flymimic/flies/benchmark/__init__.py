"""The paper's comparison end to end: composes ``data``, training and ``eval`` into tables and figures."""
