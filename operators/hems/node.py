"""Shell of the hem-element grasp detector: depth + camera info in, ranked grasp poses out."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import msgs
from pipeline.node import Input, Operator, Output, Param

from .core import HemGraspDetector


def _load(kind: str, param: str, path: str, loader):
    """``(object, None)`` or ``(None, reason)``: the reason names the param and the file."""
    if not Path(path).is_file():
        return None, f"param {param}: {kind} file {path} does not exist"
    try:
        return loader(path), None
    except Exception as exc:  # noqa: BLE001 -- a corrupt file raises zipfile, pickle, OS or value errors
        return None, f"param {param}: cannot read {kind} file {path}: {type(exc).__name__}: {exc}"


class HemGrasps(Operator):
    """Towel grasp points from hem elements and relational shape matching (paper 000, sec. III-V)."""

    inputs = {"depth": Input("sensor_msgs/msg/Image", queue=1, policy="latest",
                             pair_with=("camera_info",), pair_by="latest"),
              "camera_info": Input("sensor_msgs/msg/CameraInfo", queue=1, policy="latest",
                                   doc="intrinsics (handed over with each depth image)")}
    outputs = {"grasps": Output("geometry_msgs/msg/PoseArray", "top five grasp poses, best first"),
               "likelihood": Output("sensor_msgs/msg/Image", "32FC1 grasp likelihood in [0, 1]"),
               "elements": Output("geometry_msgs/msg/PoseArray", "hem-element frames"),
               "match": Output("std_msgs/msg/String", "id of the most similar learning sample"),
               "status": Output("laundry_msgs/msg/Status", "outcome of each frame: the status code and why")}
    params = {"database": Param(str, "", "learning database .npz written by operators.hems.database (method vote)"),
              "method": Param(str, "vote", "vote (the paper's retrieval and voting) or learned (the pair scorer)",
                              choices=("vote", "learned")),
              "model": Param(str, "", "pair-scorer model .npz written by operators.hems.scorer (method learned; "
                                     "empty = the packaged operators/hems/models/pair_scorer.npz)"),
              "transfer": Param(str, "", "how grasp points reach the input (method vote): vote (eq. 8), local "
                                         "(a local rigid fit, operators/hems/transfer.py), empty = the database's",
                                choices=("", "vote", "local"))}

    def setup(self):
        from dataclasses import replace

        from .params import HemParams

        db, self.problem = None, None            # problem: (status, detail) reported with every frame
        if self.params.method == "vote":
            if self.params.database:
                from .database import load_database
                db, why = _load("database", "database", self.params.database, load_database)
                if why:
                    self.problem = ("bad_database", why)
                else:
                    self.log.info("hems database %s: %d samples", self.params.database, len(db))
            else:
                self.problem = ("empty_database", "method vote needs param database (a learning database .npz: "
                                                  "laundry hems train), or use method learned")
        scorer = None
        if self.params.method == "learned":
            from .scorer import DEFAULT_MODEL, load_scorer
            path = self.params.model or str(DEFAULT_MODEL)
            scorer, why = _load("pair-scorer model", "model", path, load_scorer)
            if why:
                self.problem = ("no_model", why)
            else:
                self.log.info("hems scorer model %s", path)
        if self.problem:
            self.log.error("hems: %s", self.problem[1])
        params = db.params if db is not None else None
        if params is not None and self.params.transfer:
            params = replace(params, transfer=self.params.transfer)
        if self.params.method == "learned":
            params = replace(params or HemParams(), method="learned")
        self.detector = HemGraspDetector(db, params, scorer)

    def _publish(self, res, stamp, frame):
        self.publish("grasps", msgs.pose_array(res.grasp_poses.reshape(-1, 4, 4), stamp_ns=stamp, frame_id=frame))
        self.publish("likelihood", msgs.depth_image(res.likelihood if res.likelihood.ndim == 2 and res.likelihood.size
                                                    else np.zeros((1, 1), np.float32), stamp, frame))
        self.publish("elements", msgs.pose_array(res.elements.reshape(-1, 4, 4), stamp_ns=stamp, frame_id=frame))
        self.publish("match", msgs.string(res.matched_sample_id))

    def on_input(self, name, msg, meta):
        # name == "depth": its camera_info comes with it (a depth that arrives first waits for it).
        frame = msg.header.frame_id or "camera"
        stamp = meta.stamp_ns if meta.stamp_ns is not None else msgs.now_ns()
        info = meta.paired["camera_info"]
        try:
            depth = msgs.depth_array(msg)
            K = msgs.intrinsics(info)
            if (int(info.width), int(info.height)) not in ((0, 0), (depth.shape[1], depth.shape[0])):
                raise ValueError(f"depth is {depth.shape[1]}x{depth.shape[0]} but camera_info is "
                                 f"{info.width}x{info.height}")
        except ValueError as exc:
            # the candidates of an earlier frame must not stand: publish empty outputs, say why
            res = self.detector.detect(np.zeros((0, 0), np.float32), np.eye(3))
            self._publish(res, stamp, frame)
            self._status("bad_input", f"depth: {exc}", stamp, frame)
            return
        res = self.detector.detect(depth, K)
        self._publish(res, stamp, frame)
        status, detail = res.status, res.message
        if self.problem and status in ("empty_database", "no_model"):
            status, detail = self.problem
        scores = ", ".join(f"{s:.2f}" for s in res.grasp_scores)
        summary = (f"{len(res.elements)} hem elements, match {res.matched_sample_id or '-'} ({res.similarity:.3f}), "
                   f"scores [{scores}], {res.timings_s.get('total_s', 0.0):.2f} s")
        self._status(status, f"{summary}; {detail}".strip("; ") if status == "ok" else f"{detail} ({summary})",
                     stamp, frame)

    def _status(self, code, detail, stamp, frame):
        self.publish("status", msgs.status(code, detail, stamp, frame))
        self.set_status(code, detail)
