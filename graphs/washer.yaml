# Paper 001 sec. IV on the simulated world, closed loop: a ToF camera in front of a front-loader with a
# cloth hanging out of its open door (sim/world_node.py, scene washer); the washer node registers the
# machine model (FPFH + RANSAC + ICP), computes the difference map and publishes the recovery grasp poses;
# the executive grasps the best one, pulls the cloth out of the door along the drum axis and drops it
# in the basket beside the machine (destination basket); the physics decides each grasp (held: the cloth
# left the door region still pinched). `laundry experiment washer` runs it and counts;
# `laundry run graphs/washer.yaml --duration 120 --record` records it.
name: washer
namespace: laundry
rerun: {robot_urdf: baxter}
nodes:
  - id: camera
    # The world: washer scene seed 1 (its machine: door centre 0.503 m high, radius 0.168 m), the cloth hung
    # from cloth seeds 1, 1001, ... (each one simulated once, cached in runs/sim_cache); the cloth's own grid
    # (hand towel 20x32): at 12x20 a bath towel's 4.5 cm mesh held no fold the pads could close on (0 of 7).
    # sim_origin_m / sim_yaw_rad stand the machine in front of Baxter's left arm, its door facing the
    # robot: door centre 0.66 m in front of the torso frame, 0.40 m to the left, 0.03 m above it; the floor
    # 0.47 m below the torso frame (the bin world's is 0.58 m: with the door that low, grasps with a
    # horizontal approach 0.26 m below its centre, where the cloth hangs, are out of the arm's reach).
    # basket_m puts the basket 0.40 m in front of the machine and 0.35 m to its right (the robot's left).
    # rehang every_grasp: after every grasp, held or missed, the next configuration is hung in (paper 001
    # sec. VI-A: "after each grasp, the cloth is rearranged manually in a new configuration along the drum
    # door"); when_out keeps a cloth still hanging out for the next grasp. The executive's phase input:
    # a configuration it gives up (none of its poses in reach) is replaced too.
    # python -m robot.reach --washer measures the cycle over the door region (robot/README.md).
    operator: sim.world_node:SimWorld
    params: {scene: washer, cloth: hand_towel, grid: [], profile: picoflexx, rate_hz: 2, seed: 1,
             cache_dir: runs/sim_cache, sim_origin_m: [-0.1853, 0.2073, -0.473], sim_yaw_rad: 0.1679,
             basket_m: [0.40, -0.35], rehang: every_grasp}
    inputs: {ee_pose: driver/ee_pose, gripper: driver/gripper_state, executive_phase: executive/phase}
    restart: on-failure

  - id: washer
    operator: operators.washer.node:WasherRecovery
    # The machine of the world's scene seed 1 (python -c "from sim.scenes import make_scene;
    # print(make_scene('washer', 1).params['washer'])"): P_O is built for it at start; the door angle is
    # estimated per frame; the world's up comes from the camera's world -> camera transform on tf.
    # min_fused_frames 8: grasps only from the pinch replay over 8 frames of the static view (after the cloth
    # moved, the first 7 frames' grasps are held back, status fusing).
    params: {machine: {door_center_height_m: 0.5032, door_radius_m: 0.1684}, min_fused_frames: 8}
    inputs: {depth: camera/depth, camera_info: camera/camera_info, tf: camera/tf}
    restart: on-failure

  - id: executive
    operator: robot.nodes:GraspExecutive
    # give_up_after: 20 poses in a row out of reach (a whole ranked list) and the configuration is given
    # up (phase unreachable): the world hangs the next one in instead of the run stalling.
    # home_after_cycle: back home in joint space after every cycle: the arm left over the basket sat near
    # the limits of left_s0 and left_w1, from where the reach check found most poses out of reach.
    params: {arm: baxter_left, destination: basket, reach_check: 5, give_up_after: 20, home_after_cycle: true}
    inputs: {grasps: washer/grasps, tf: camera/tf, joint_states: driver/joint_states, outcome: camera/grasp_outcome}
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
