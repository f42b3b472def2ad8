"""Wrinkle-based grasp poses (issue 6; paper 001, Caporali, Bedada, Palli, sec. III).

Core (pure numpy/scipy/Open3D, no Zenoh): ``detect_grasps(depth_m, K, params)`` for bin picking from an
organized depth image, ``grasps_from_cloud(points, plane, params, drum_centre=...)`` for an already
segmented cloud (washer recovery). Shell: ``operators.wrinkles.node:WrinkleGrasps``.
Evaluation: ``evaluate.evaluate(data_dir)``; timing: ``bench.run()``; test scenes: ``evaluation.wrinkles.scenes``.
"""

from .core import STATUSES, WrinkleParams, WrinkleResult, detect_grasps, grasps_from_cloud

__all__ = ["STATUSES", "WrinkleParams", "WrinkleResult", "detect_grasps", "grasps_from_cloud"]
