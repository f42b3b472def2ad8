"""``laundry ps``: the live nodes of a running graph, from liveliness tokens and health messages."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import zenoh

from . import bus, msgs


def _endpoint(run: str | None, connect: str | None) -> tuple[str, str]:
    if connect:
        return connect, "laundry"
    run_dir = Path(run) if run else Path("runs") / "latest"
    info_path = run_dir / "bus.json"
    try:
        info = json.loads(info_path.read_text())
    except (OSError, ValueError):
        raise SystemExit(f"laundry ps: no running graph found ({info_path} is missing); "
                         "pass --run DIR or --connect ENDPOINT")
    return info["endpoint"], info["namespace"]


def collect(endpoint: str, namespace: str, wait_s: float):
    cfg = bus.config(connect=[endpoint], listen=[])
    cfg.insert_json5("mode", '"client"')
    s = zenoh.open(cfg)
    health: dict[str, object] = {}
    try:
        sub = s.declare_subscriber(f"{namespace}/_health/*",
                                   lambda smp: health.__setitem__(str(smp.key_expr).rsplit("/", 1)[-1],
                                                                  msgs.decode(smp.payload.to_bytes(),
                                                                              "laundry_msgs/msg/Health")))
        live = set()
        for reply in s.liveliness().get(f"{namespace}/_live/*", timeout=wait_s):
            if reply.ok is not None:
                live.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        t_end = time.monotonic() + wait_s
        while time.monotonic() < t_end and not live <= set(health):
            time.sleep(0.05)
        sub.undeclare()
    finally:
        s.close()
    return live, health


def ps(run: str | None, connect: str | None, wait_s: float) -> int:
    endpoint, namespace = _endpoint(run, connect)
    live, health = collect(endpoint, namespace, wait_s)
    if not live and not health:
        print(f"no live nodes at {endpoint} (namespace {namespace!r})")
        return 1
    print(f"{'NODE':<14} {'HOST':<10} {'PID':>7} {'RST':>3} {'STATUS':<12} {'KEY':<34} {'DIR':<3} {'COUNT':>8} {'RATE/s':>8} "
          f"{'LAT ms':>8} {'DROP':>6} {'MISS':>6} {'BAD':>5}")
    for node in sorted(live | set(health)):
        h = health.get(node)
        if h is None:
            print(f"{node:<14} {'?':<10} {'?':>7} {'?':>3} {'(no health yet)':<12}")
            continue
        first = True
        rows = h.keys or [None]
        for k in rows:
            status = h.status if node in live else "starting"
            head = f"{node:<14} {h.host or '-':<10} {h.pid:>7} {h.restarts:>3} {status:<12}" if first else " " * 50
            first = False
            if k is None:
                print(head)
                continue
            lat = "-" if math.isnan(k.latency_ms) else f"{k.latency_ms:.1f}"
            print(f"{head} {k.key:<34} {k.direction:<3} {k.count:>8} {k.rate_hz:>8.1f} {lat:>8} {k.dropped:>6} "
                  f"{k.missed:>6} {k.decode_errors:>5}")
        if h.detail:
            print(f"{'':<26} detail: {h.detail}")
    return 0
