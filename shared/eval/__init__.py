"""Accuracy and MOT metrics of tracks against ground truth."""
