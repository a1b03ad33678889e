"""The BQP crowd tracker: per-frame joint assignment of every target to a candidate.

Transport-free: the offline ``crowdtrack track`` and the distributed tracker
workers both run :class:`crowdtrack.tracking.tracker.Tracker`.
"""
