"""Small example operators: a counter source, a scaler and a sink. Used by the framework's own
tests and benchmarks, and as the shortest illustration of the operator API."""

from __future__ import annotations

import json
import os
import time

import numpy as np

from . import msgs
from .node import Input, Operator, Output, Param


class Counter(Operator):
    """Publishes std_msgs/Float64 0, 1, 2, ... at ``rate_hz``; stops after ``count`` when > 0."""

    outputs = {"value": Output("std_msgs/msg/Float64", "the running count")}
    params = {"rate_hz": Param(float, 20.0, "publish rate", unit="Hz"),
              "count": Param(int, 0, "stop after this many messages (0 = never)")}

    def setup(self):
        self.n = 0
        self.add_timer(1.0 / self.params.rate_hz, self.tick)

    def tick(self):
        self.publish("value", msgs.make("std_msgs/msg/Float64", data=float(self.n)))
        self.n += 1
        if self.params.count and self.n >= self.params.count:
            self.request_stop()


class Scale(Operator):
    """Multiplies each Float64 by ``gain``; raises once ``fail_at`` is reached (for restart tests)."""

    inputs = {"x": Input("std_msgs/msg/Float64", queue=16, policy="block")}
    outputs = {"y": Output("std_msgs/msg/Float64")}
    params = {"gain": Param(float, 2.0, "factor applied to x"),
              "fail_at": Param(float, -1.0, "raise RuntimeError when x >= this value (negative = never)")}

    def on_input(self, name, msg, meta):
        if 0 <= self.params.fail_at <= msg.data:
            raise RuntimeError(f"fail_at value {self.params.fail_at} reached by x={msg.data}")
        self.publish("y", msgs.make("std_msgs/msg/Float64", data=msg.data * self.params.gain))


class Sink(Operator):
    """Appends every received Float64 as a JSON line {"pid", "value", "seq"} to ``path``."""

    inputs = {"x": Input("std_msgs/msg/Float64", queue=64, policy="block")}
    params = {"path": Param(str, "", "JSON-lines file to append to")}

    def setup(self):
        self.f = open(self.params.path, "a", buffering=1) if self.params.path else None

    def on_input(self, name, msg, meta):
        if self.f:
            self.f.write(json.dumps({"pid": os.getpid(), "value": msg.data, "seq": meta.seq}) + "\n")

    def stop(self):
        if self.f:
            self.f.close()


class Exclusive(Operator):
    """A ``block`` input and a 2 ms timer that write, at stop, to ``path`` (JSON): the values received,
    how often two handlers overlapped (must be 0) and how many messages were handled off the main
    thread (inline delivery, see ``pipeline.runtime.INLINE``). ``handler_ms`` makes each message slow."""

    inputs = {"x": Input("std_msgs/msg/Float64", queue=8, policy="block")}
    params = {"path": Param(str, "", "JSON file written at stop, or once ``count`` messages came"),
              "count": Param(int, 0, "write the report after this many messages (0 = at stop only)"),
              "handler_ms": Param(float, 0.0, "time each message's handler takes", unit="ms")}

    def setup(self):
        import threading

        self.main = threading.get_ident()
        self.busy = False
        self.values, self.overlaps, self.off_main, self.ticks = [], 0, 0, 0
        self.add_timer(0.002, self.tick)

    def _enter(self):
        if self.busy:
            self.overlaps += 1
        self.busy = True

    def tick(self):
        self._enter()
        self.ticks += 1
        time.sleep(0.0002)
        self.busy = False

    def on_input(self, name, msg, meta):
        import threading

        self._enter()
        self.values.append(msg.data)
        self.off_main += threading.get_ident() != self.main
        if self.params.handler_ms > 0:
            time.sleep(self.params.handler_ms / 1000.0)
        self.busy = False
        if len(self.values) == self.params.count:
            self.stop()

    def stop(self):
        tmp = self.params.path + ".tmp"
        with open(tmp, "w") as f:
            json.dump({"values": self.values, "overlaps": self.overlaps, "off_main": self.off_main,
                       "ticks": self.ticks}, f)
        os.replace(tmp, self.params.path)


class Hang(Operator):
    """Sleeps forever in setup (for tests: a node hanging in start-up must not hang the graph)."""

    outputs = {"value": Output("std_msgs/msg/Float64")}

    def setup(self):
        while True:
            time.sleep(1)


class BytesSource(Operator):
    """Publishes 32FC1 images of ``size_bytes`` at ``rate_hz`` (0 = as fast as possible), stamped now."""

    outputs = {"image": Output("sensor_msgs/msg/Image")}
    params = {"size_bytes": Param(int, 1_228_800, "payload size", unit="bytes"),
              "rate_hz": Param(float, 30.0, "publish rate (0 = as fast as possible)", unit="Hz"),
              "count": Param(int, 0, "stop after this many (0 = never)")}

    def setup(self):
        n = max(1, self.params.size_bytes // 4)
        w = min(n, 640)
        self.arr = np.random.default_rng(0).random((max(1, n // w), w), dtype=np.float32)
        self.n = 0
        self.add_timer(1.0 / self.params.rate_hz if self.params.rate_hz > 0 else 1e-6, self.tick)

    def tick(self):
        self.publish("image", msgs.depth_image(self.arr, time.time_ns(), "camera"))
        self.n += 1
        if self.params.count and self.n >= self.params.count:
            self.request_stop()


class Slow(Operator):
    """Takes ``delay_s`` per message on a keep-latest input of depth 1: shows counted drops."""

    inputs = {"x": Input("std_msgs/msg/Float64", queue=1, policy="latest")}
    outputs = {"y": Output("std_msgs/msg/Float64")}
    params = {"delay_s": Param(float, 0.05, "time spent per message", unit="s")}

    def on_input(self, name, msg, meta):
        time.sleep(self.params.delay_s)
        self.publish("y", msg)


class Relabel(Operator):
    """Passes images on; every ``every``-th one with ``header.frame_id`` set to ``frame_id`` first
    (the others go out unchanged: the runtime forwards their received bytes)."""

    inputs = {"image": Input("sensor_msgs/msg/Image", queue=4, policy="block")}
    outputs = {"image": Output("sensor_msgs/msg/Image")}
    params = {"every": Param(int, 2, "relabel one image in this many"),
              "frame_id": Param(str, "relabelled", "the new frame id")}

    def setup(self):
        self.n = 0

    def on_input(self, name, msg, meta):
        self.n += 1
        if self.n % self.params.every == 0:
            msg.header.frame_id = self.params.frame_id
        self.publish("image", msg)


class Trespasser(Operator):
    """Tries to publish where it may not (for the access-control tests): an undeclared output
    through the API, and a foreign key straight through its Zenoh session."""

    outputs = {"value": Output("std_msgs/msg/Float64")}
    params = {"foreign_key": Param(str, "laundry/victim/y", "key of another node to write to")}

    def setup(self):
        self.add_timer(0.05, self.tick)

    def tick(self):
        m = msgs.make("std_msgs/msg/Float64", data=-1.0)
        self.publish("not_mine", m)
        self._runtime.session.put(self.params.foreign_key, msgs.encode(m))
        self.publish("value", msgs.make("std_msgs/msg/Float64", data=1.0))
