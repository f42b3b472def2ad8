# The default graph: what `laundry run` and `make demo` launch. Paper 001's bin picking on the
# simulated world: an eye-in-hand ToF camera over a bin of crumpled cloth, wrinkle-based grasp
# poses, and a 7-DoF arm (Baxter's left arm) executing the best one through the task-priority
# controller. Nodes are added here as their operators land, so `laundry run` always runs the
# most complete graph that exists.
name: laundry
namespace: laundry
rerun: {robot_urdf: baxter}   # the monitor draws the arm from the joint states
nodes:
  - id: camera
    operator: operators.camera:Camera
    # The first run simulates the scene (15-60 s); it is cached in runs/sim_cache for the next ones.
    # sim_origin_m places the simulated world in the robot's: the floor 0.64 m below Baxter's torso
    # frame and the bin in front of the left arm, where grasp, 1 m lift and release are reachable
    # (measured: at -0.61 m the lift falls 4 cm short, at -0.72 m the approach 8 cm).
    params: {source: sim, scene: bin, cloth: hand_towel, profile: picoflexx, rate_hz: 5, seed: 0,
             cache_dir: runs/sim_cache, sim_origin_m: [-0.15, 0.26, -0.64]}
    restart: on-failure

  - id: wrinkles
    operator: operators.wrinkles.node:WrinkleGrasps
    inputs: {depth: camera/depth, camera_info: camera/camera_info}
    restart: on-failure

  - id: executive
    operator: robot.nodes:GraspExecutive
    params: {arm: baxter_left, destination: bin}
    inputs: {grasps: wrinkles/grasps, tf: camera/tf, joint_states: driver/joint_states}
    restart: on-failure

  - id: controller
    operator: robot.nodes:Controller
    params: {arm: baxter_left, dt_s: 0.01, form: pinv}
    inputs: {joint_states: driver/joint_states, target: executive/target, target_velocity: executive/target_velocity}
    restart: on-failure

  - id: driver
    operator: robot.nodes:Driver
    params: {arm: baxter_left, rate_hz: 100}
    inputs: {command: controller/command, gripper: executive/gripper}
    restart: on-failure
