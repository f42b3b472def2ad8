"""``laundry sim record``: a simulated camera stream written straight to MCAP, no bus needed.

One scene is simulated (``sim.dataset.make_sample``), then ``frames`` frames are rendered from the
scene's camera pose, each with fresh sensor noise, stamped ``1 / rate_hz`` apart, and written with the
framework's ``RecordingWriter`` exactly as a live ``Camera`` node would have published them:
``<ns>/<node>/depth`` (32FC1), ``<ns>/<node>/camera_info`` and ``<ns>/tf`` (world -> camera), with
per-publisher sequence numbers. So ``laundry replay FILE --graph pipeline.yaml`` can stand the file
in for the camera node. The scene's ground truth goes beside it as ``<stem>_scene.npz`` / ``.json``
(the npz + JSON format of sim/README.md), for scoring what the graph made of the stream.

The ground truth also travels in the recording, once per scene at the first frame's stamp (the scene
and the camera do not move), on ``<ns>/<node>/truth/...`` keys that replay with the stream:
``depth_clean`` (32FC1 m, NaN = nothing hit), ``cloth_mask`` and ``hem_mask`` (mono8, 255 = in),
``ridge_map`` (32FC1: +1 ridge, -1 valley, 0), ``uv`` (32FC2 material coordinates, NaN off cloth) and
``corners`` (``laundry_msgs/msg/Corners``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .dataset import make_sample, render_frame, save_sample_as
from .geometry import merge_convex_parts
from .render import Renderer


def record(out: str | Path, scene: str = "bin", cloth: str = "hand_towel", frames: int = 20, seed: int = 0,
           rate_hz: float = 5.0, profile: str | None = None, grid: tuple[int, int] | None = None,
           namespace: str = "laundry", node_id: str = "camera", max_attempts: int = 20) -> dict:
    """Write the MCAP ``out`` and the scene's ground truth beside it; returns a summary dict."""
    from pipeline import msgs
    from pipeline.recording.writer import RecordingWriter

    out = Path(out)
    t0 = time.perf_counter()
    sample, stats, scene_seed = None, {}, None
    for a in range(max_attempts):
        scene_seed = seed * 1000 + a
        sample, stats = make_sample(scene, cloth, scene_seed, profile, grid)
        if sample is not None:
            break
    if sample is None:
        raise RuntimeError(f"no usable {scene} scene in {max_attempts} attempts from seed {seed}")
    a = sample.arrays
    verts = a["mesh_vertices"] if sample.spec is not None else None
    faces = a["mesh_faces"] if sample.spec is not None else None
    sv, sf = merge_convex_parts(sample.scene.parts)
    renderer = Renderer(sv, sf, verts, faces)
    K, T, prof = a["K"], a["T_world_camera"], sample.profile
    meta = {"source": "sim record", "scene": scene, "cloth": cloth, "scene_seed": str(scene_seed),
            "camera_profile": prof.name, "namespace": namespace, "node": node_id}
    writer = RecordingWriter(out, metadata=meta)
    start_ns = time.time_ns()
    epoch = int(start_ns & 0x7FFFFFFF)
    keys = {"depth": (f"{namespace}/{node_id}/depth", "sensor_msgs/msg/Image"),
            "camera_info": (f"{namespace}/{node_id}/camera_info", "sensor_msgs/msg/CameraInfo"),
            "tf": (f"{namespace}/tf", "tf2_msgs/msg/TFMessage")}
    truth = truth_messages(a, start_ns, namespace, node_id)
    try:
        for key, typename, m in truth:
            writer.write(key, typename, bytes(msgs.encode(m, typename)), start_ns, attachment=(1, start_ns, epoch))
        for i in range(frames):
            stamp = start_ns + int(round(i * 1e9 / rate_hz))
            f = render_frame(sample.scene, sample.spec, verts, faces, prof, T, np.random.default_rng([scene_seed, 5, i]),
                             renderer=renderer, with_ground_truth=False)
            body = {"depth": msgs.depth_image(f.arrays["depth_m"], stamp, "camera"),
                    "camera_info": msgs.camera_info(K, prof.width, prof.height, stamp, "camera"),
                    "tf": msgs.tf_message([("world", "camera", T, stamp)])}
            for name, (key, typename) in keys.items():
                writer.write(key, typename, bytes(msgs.encode(body[name], typename)), stamp,
                             attachment=(i + 1, stamp, epoch))
    finally:
        writer.close()
    gt = save_sample_as(sample, out.with_name(out.stem + "_scene"))
    summary = {"mcap": str(out), "ground_truth": str(gt), "frames": frames,
               "scene_seed": scene_seed, "keys": [k for k, _ in keys.values()] + [k for k, _, _ in truth],
               "wall_s": round(time.perf_counter() - t0, 2), "settle": stats}
    return json.loads(json.dumps(summary, default=str))


def truth_messages(a: dict, stamp_ns: int, namespace: str = "laundry", node_id: str = "camera") -> list:
    """(key, type, message) of a scene's ground truth, for ``<ns>/<node>/truth/...``."""
    from pipeline import msgs

    base = f"{namespace}/{node_id}/truth"
    image = "sensor_msgs/msg/Image"
    uv = np.ascontiguousarray(a["uv"], dtype=np.float32)
    h, w = uv.shape[:2]
    uv_msg = msgs.msg_class(image)(header=msgs.header(stamp_ns, "camera"), height=h, width=w, encoding="32FC2",
                                   is_bigendian=0, step=w * 8, data=uv.view(np.uint8).reshape(-1))
    corners = msgs.make("laundry_msgs/msg/Corners", header=msgs.header(stamp_ns, "camera"),
                        ids=np.asarray(a["corner_ids"], dtype=np.int32),
                        x_px=np.asarray(a["corner_px"], dtype=np.float64).reshape(-1, 2)[:, 0].copy(),
                        y_px=np.asarray(a["corner_px"], dtype=np.float64).reshape(-1, 2)[:, 1].copy(),
                        visible=np.asarray(a["corner_visible"], dtype=bool))
    return [
        (f"{base}/depth_clean", image, msgs.depth_image(a["depth_clean_m"], stamp_ns, "camera")),
        (f"{base}/cloth_mask", image, msgs.mono8_image(np.asarray(a["cloth_mask"], np.uint8) * 255, stamp_ns, "camera")),
        (f"{base}/hem_mask", image, msgs.mono8_image(np.asarray(a["hem_mask"], np.uint8) * 255, stamp_ns, "camera")),
        (f"{base}/ridge_map", image, msgs.depth_image(np.asarray(a["ridge_map"], np.float32), stamp_ns, "camera")),
        (f"{base}/uv", image, uv_msg),
        (f"{base}/corners", "laundry_msgs/msg/Corners", corners),
    ]
