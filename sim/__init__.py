"""The simulated world (issue 5): MuJoCo flex cloth in bin / table / washer scenes, Open3D-rendered
depth with sensor noise, exact ground truth, and a physics grasp check. See sim/README.md.

Modules: ``cloth`` (cloth specs), ``scenes`` / ``washer`` (static geometry), ``physics`` (MuJoCo world),
``crumple`` (crumpling process, settle, rejection), ``camera`` (profiles, poses), ``render`` (ray
casting), ``noise`` (sensor models), ``groundtruth``, ``dataset`` (make / save / load / generate),
``grasp`` (check_grasp), ``world`` (the closed loop's physics: bin, clothes, gripper),
``grasp_cycle`` (one grasp replayed from the robot's trajectory, its outcome record), ``world_node``
(the ``SimWorld`` operator), ``cli``.
"""
