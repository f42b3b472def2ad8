"""Evaluation, benchmarks and synthetic scenes of sim."""
