"""Loaded by every Python process started with this folder on PYTHONPATH (see
cpusplit.py): splits a tracker worker's or the merger's CPU by function when
CPUSPLIT_DIR is set."""
import os

if os.environ.get("CPUSPLIT_DIR"):
    import cpusplit

    cpusplit.install()

if os.environ.get("TIMELINE_DIR"):
    import timeline

    timeline.install()
