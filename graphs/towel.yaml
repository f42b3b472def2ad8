# Towel grasp points (paper 000 and the learned pair scorer) on the simulated world: an xtion-class
# camera above a table with a hand towel on it; the hems node extracts hem elements and publishes the
# five best grasp poses, the likelihood image and the element frames (laundry run graphs/towel.yaml).
# The packaged model (operators/hems/models/pair_scorer.npz, `make hems-model`) needs no training.
# Your own clouds: --set camera.source=files --set camera.path=DIR, a folder of organized .pcd (ascii or
# binary) or (H, W, 3) .npy clouds in metres, camera frame (intrinsics fitted to the points); depth PNG
# (mm) or (H, W) .npy also need --set 'camera.K=[fx, fy, cx, cy]' (operators/camera.py).
# Rerun (--rerun spawn, or --rerun save FILE.rrd): /laundry/hems/grasps (the top five, ranked 1-5),
# /laundry/hems/elements (hem-element frames), /laundry/hems/likelihood (the map), /laundry/hems/status.
name: towel
namespace: laundry
nodes:
  - id: camera
    operator: operators.camera:Camera
    # The first run simulates the scene (10-30 s); it is cached in runs/sim_cache for the next ones.
    params: {source: sim, scene: table, cloth: hand_towel, grid: [14, 22], rate_hz: 1, seed: 0, cache_dir: runs/sim_cache}
    restart: on-failure

  - id: hems
    operator: operators.hems.node:HemGrasps
    params: {method: learned}
    inputs: {depth: camera/depth, camera_info: camera/camera_info}
    restart: on-failure
