# Paper 001 sec. IV on the simulated world: a ToF camera in front of a front-loader with a hand towel
# hanging out of its open door; the washer node registers the machine model (FPFH + RANSAC + ICP),
# computes the difference map and publishes the recovery (push-back) grasp poses, farthest from the drum
# centre first. No arm executes them here (laundry run graphs/washer.yaml --duration 30 --record).
name: washer
namespace: laundry
nodes:
  - id: camera
    operator: operators.camera:Camera
    # The first run simulates the scene (15-60 s); it is cached in runs/sim_cache for the next ones.
    params: {source: sim, scene: washer, cloth: hand_towel, rate_hz: 2, seed: 0, cache_dir: runs/sim_cache}
    restart: on-failure

  - id: washer
    operator: operators.washer.node:WasherRecovery
    # The machine of this scene: camera seed 0 simulates sim scene 0 (rejected: the towel fell in) and
    # then 1, whose machine is python -c "from sim.scenes import make_scene;
    # print(make_scene('washer', 1).params['washer'])". P_O is built for it at start; the door angle is
    # estimated per frame; the world's up comes from the camera's world -> camera transform on tf.
    params: {machine: {door_center_height_m: 0.5032, door_radius_m: 0.1684}}
    inputs: {depth: camera/depth, camera_info: camera/camera_info, tf: camera/tf}
    restart: on-failure
