"""Evaluations, benchmarks and synthetic test scenes of the operators, the simulated world and the robot.

The top layer: it imports pipeline, geometry, sim, operators and robot; nothing imports it but the
command line (each evaluation and benchmark registers itself as a ``laundry eval`` / ``laundry bench`` verb).
"""
