"""Evaluation, benchmarks and synthetic scenes of wrinkles."""
