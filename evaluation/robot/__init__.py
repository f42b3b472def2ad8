"""Benchmarks and evaluations of the robot package, registered as ``laundry bench`` / ``laundry eval``."""
