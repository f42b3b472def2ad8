# The default graph: what `laundry run` and `make demo` launch. Paper 001's bin picking on the
# simulated world: an eye-in-hand ToF camera over a bin of crumpled cloth, wrinkle-based grasp
# poses, and a 7-DoF arm (Baxter's left arm) executing the best one through the task-priority
# controller; the simulated world closes the loop (the physics decides each grasp's outcome, the
# executive prints the success rate per cloth). Nodes are added here as their operators land, so `laundry run` always runs the
# most complete graph that exists.
name: laundry
namespace: laundry
rerun: {robot_urdf: baxter}   # the monitor draws the arm from the joint states
nodes:
  - id: camera
    # The simulated world (sim/world_node.py): the bin of cloth under the depth camera, whose gripper follows
    # the arm's end effector; the physics decides whether a grasp held. Same outputs as the Camera node
    # (depth, camera_info, tf), plus world_state and grasp_outcome. The first run simulates the scene
    # (~10 s at this grid); it is cached in runs/sim_cache for the next ones. The 12x20 cloth grid keeps
    # the physics near real time on 2 cores (20x32: 3-5x slower than real time, see docs/experiments/robot.md).
    # seed 1: the bin all the arm's checks were made with (other seeds place bins up to 0.30 m deep and
    # farther away, where some grasps are out of reach). sim_origin_m / sim_yaw_rad place the simulated
    # world in the robot's: turned so that the bin's long side runs across the robot (its centre 0.45 m
    # in front of Baxter's torso frame, 0.30 m to the left, in front of the left arm; floor 0.57 m below
    # the torso frame). From there grasp, a 1 m lift straight up and release are reachable over the bin
    # (python -m robot.reach: 35 of 36 grid cycles, robot/README.md).
    operator: sim.world_node:SimWorld
    params: {cloth: hand_towel, clothes: 1, grid: [12, 20], profile: picoflexx, rate_hz: 5, seed: 1,
             cache_dir: runs/sim_cache, sim_origin_m: [0.121, 0.774, -0.582], sim_yaw_rad: -1.07}
    inputs: {ee_pose: driver/ee_pose, gripper: driver/gripper_state}
    restart: on-failure

  - id: wrinkles
    operator: operators.wrinkles.node:WrinkleGrasps
    inputs: {depth: camera/depth, camera_info: camera/camera_info}
    restart: on-failure

  - id: executive
    operator: robot.nodes:GraspExecutive
    params: {arm: baxter_left, destination: bin}
    inputs: {grasps: wrinkles/grasps, tf: camera/tf, joint_states: driver/joint_states, outcome: camera/grasp_outcome}
    restart: on-failure

  - id: controller
    operator: robot.nodes:Controller
    params: {arm: baxter_left, dt_s: 0.01, form: pinv}
    inputs: {joint_states: driver/joint_states, target: executive/target, target_velocity: executive/target_velocity,
             orientation_activation: executive/orientation_activation, joint_target: executive/joint_target}
    restart: on-failure

  - id: driver
    operator: robot.nodes:Driver
    params: {arm: baxter_left, rate_hz: 100}
    inputs: {command: controller/command, gripper: executive/gripper}
    restart: on-failure
