"""Crowd scenes with ground truth: simulated crowds and real trajectories, rendered to video."""

from crowdtrack.scenes.motion import Motion

__all__ = ["Motion"]
