"""The thesis's chapter 5 end to end: composes ``learn`` and ``eval`` into tables and figures."""
