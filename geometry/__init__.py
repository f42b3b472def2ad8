"""Geometry shared by the simulated world, the perception operators and the robot.

A leaf package: numpy, scipy and Open3D only; it imports nothing of the project. Camera projection and
back-projection, plane fitting, depth ray-casting over triangle meshes, rotations and quaternions,
and the parallel gripper.
"""
