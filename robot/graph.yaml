# The robot side of the graph (pipeline.yaml runs the same three nodes): simulated driver,
# task-priority controller and grasp executive. The executive takes grasps from an absolute key
# (any grasp source publishing there) and T_world_camera from /laundry/tf.
name: robot
namespace: laundry
nodes:
  - id: driver
    operator: robot.nodes:Driver
    params: {arm: baxter_left, rate_hz: 100}
    inputs: {command: controller/command, gripper: executive/gripper}
  - id: controller
    operator: robot.nodes:Controller
    params: {arm: baxter_left, dt_s: 0.01, form: pinv}
    inputs: {joint_states: driver/joint_states, target: executive/target, target_velocity: executive/target_velocity,
             orientation_activation: executive/orientation_activation, joint_target: executive/joint_target}
  - id: executive
    operator: robot.nodes:GraspExecutive
    params: {arm: baxter_left, destination: drum}
    inputs: {grasps: /laundry/grasps/grasps, tf: /laundry/tf, joint_states: driver/joint_states}
