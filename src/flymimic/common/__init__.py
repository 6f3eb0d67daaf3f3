"""What every layer shares: atomic writes, figures, statistics, the process pool.

Imports nothing of flymimic.
"""
