"""Benchmarks: ``crowdtrack bench TARGET`` prints a table and can write JSON.

Speed is measured here, never in timed test assertions; where two things are
compared they are measured in one run, as ratios, because the machines are
shared and noisy.
"""
