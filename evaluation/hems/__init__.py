"""Evaluation, benchmarks and synthetic scenes of hems."""
