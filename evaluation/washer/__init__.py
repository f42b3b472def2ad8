"""Evaluation, benchmarks and synthetic scenes of washer."""
