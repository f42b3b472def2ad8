"""Shell of the hem-element grasp detector: depth + camera info in, ranked grasp poses out."""

from __future__ import annotations

import numpy as np

from pipeline import msgs
from pipeline.node import Input, Operator, Output, Param

from .core import HemGraspDetector


class HemGrasps(Operator):
    """Towel grasp points from hem elements and relational shape matching (paper 000, sec. III-V)."""

    inputs = {"depth": Input("sensor_msgs/msg/Image", queue=1, policy="latest",
                             pair_with=("camera_info",), pair_by="latest"),
              "camera_info": Input("sensor_msgs/msg/CameraInfo", queue=1, policy="latest",
                                   doc="intrinsics (handed over with each depth image)")}
    outputs = {"grasps": Output("geometry_msgs/msg/PoseArray", "top five grasp poses, best first"),
               "likelihood": Output("sensor_msgs/msg/Image", "32FC1 grasp likelihood in [0, 1]"),
               "elements": Output("geometry_msgs/msg/PoseArray", "hem-element frames"),
               "match": Output("std_msgs/msg/String", "id of the most similar learning sample")}
    params = {"database": Param(str, "", "learning database .npz written by operators.hems.database"),
              "method": Param(str, "vote", "vote (the paper's retrieval and voting) or learned (the pair scorer)"),
              "model": Param(str, "", "pair-scorer model .npz written by operators.hems.scorer (method learned; "
                                     "empty = the packaged operators/hems/models/pair_scorer.npz)")}

    def setup(self):
        db = None
        if self.params.database:
            from .database import load_database
            try:
                db = load_database(self.params.database)
                self.log.info("hems database %s: %d samples", self.params.database, len(db))
            except (OSError, ValueError, KeyError) as exc:
                self.log.error("cannot load hems database %s: %s", self.params.database, exc)
        scorer = None
        if self.params.method not in ("vote", "learned"):
            self.log.error("hems: method %r is neither vote nor learned; using vote", self.params.method)
        if self.params.method == "learned":
            from .scorer import DEFAULT_MODEL, load_scorer
            path = self.params.model or str(DEFAULT_MODEL)
            try:
                scorer = load_scorer(path)
                self.log.info("hems scorer model %s", path)
            except (OSError, ValueError, KeyError) as exc:
                self.log.error("cannot load hems scorer model %s: %s", path, exc)
        params = db.params if db is not None else None
        if self.params.method == "learned":
            from dataclasses import replace

            from .params import HemParams
            params = replace(params or HemParams(), method="learned")
        self.detector = HemGraspDetector(db, params, scorer)

    def on_input(self, name, msg, meta):
        # name == "depth": its camera_info comes with it (a depth that arrives first waits for it).
        frame = msg.header.frame_id or "camera"
        try:
            depth = msgs.depth_array(msg)
        except ValueError as exc:
            self.set_status("bad_input", str(exc))
            return
        res = self.detector.detect(depth, msgs.intrinsics(meta.paired["camera_info"]))
        stamp = meta.stamp_ns if meta.stamp_ns is not None else msgs.now_ns()
        self.publish("grasps", msgs.pose_array(res.grasp_poses.reshape(-1, 4, 4), stamp_ns=stamp, frame_id=frame))
        self.publish("likelihood", msgs.depth_image(res.likelihood if res.likelihood.ndim == 2
                                                    else np.zeros((1, 1), np.float32), stamp, frame))
        self.publish("elements", msgs.pose_array(res.elements.reshape(-1, 4, 4), stamp_ns=stamp, frame_id=frame))
        self.publish("match", msgs.string(res.matched_sample_id))
        scores = ", ".join(f"{s:.2f}" for s in res.grasp_scores)
        self.set_status(res.status, f"{len(res.elements)} hem elements, match {res.matched_sample_id or '-'} "
                                    f"({res.similarity:.3f}), scores [{scores}], "
                                    f"{res.timings_s.get('total_s', 0.0):.2f} s {res.message}".strip())
