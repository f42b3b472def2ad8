"""Giving way to a busy machine: the monitor's per-key rate governor and its threads' priorities.

Niceness alone does not keep the monitor from costing a saturated graph throughput (measured: 0.67-0.88
of it at 30 images/s logged, 0.2 cores, while a tap subscriber that drops everything costs nothing
measurable): the graph's processes block on the transport often enough that a niced thread still
runs, and its decoding and logging of MB images compete for memory bandwidth and caches. So the
per-key rate also follows what the rest of the machine leaves free (/proc/stat minus the monitor's own
CPU time): below ``BUSY_FREE_FRACTION`` free the rate halves every ``BUSY_PERIOD_S`` down to
``BUSY_MIN_RATE_HZ`` per key, above it it doubles back to ``max_rate_hz`` (``BusyGovernor``). The
monitor's working threads run at niceness ``MONITOR_NICE`` (``yield_cpu``), back to normal at stop
(``normal_priority``).
"""

from __future__ import annotations

import os
import time

MONITOR_NICE = 19        # the monitor's niceness: the lowest, the operators come first
BUSY_FREE_FRACTION = 0.15
BUSY_PERIOD_S = 0.5
BUSY_MIN_RATE_HZ = 1.0


def thread_ids() -> list[int]:
    """Native ids of this process's threads ([0], the calling thread, where /proc is not readable)."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def next_rate_scale(scale: float, free_fraction: float, min_scale: float) -> float:
    """Multiplicative decrease / increase of the rate scale (in [min_scale, 1]) from the fraction of
    the machine's CPU the other processes leave free."""
    if free_fraction < BUSY_FREE_FRACTION:
        return max(min_scale, scale / 2.0)
    return min(1.0, scale * 2.0)


class BusyGovernor:
    """The rate scale of the monitor (module docstring); 1 where /proc/stat is not readable."""

    def __init__(self, max_rate_hz: float):
        self.min_scale = min(1.0, BUSY_MIN_RATE_HZ / max_rate_hz) if max_rate_hz > 0 else 1.0
        self.scale = 1.0
        self.next_t = 0.0
        self.throttled_s = 0.0
        self.min_seen = 1.0
        self.tick_s = 1.0 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 0.01
        self.prev = self._read()

    def _read(self):
        try:
            with open("/proc/stat") as f:
                v = [int(x) for x in f.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        idle = v[3] + (v[4] if len(v) > 4 else 0)
        return sum(v[:8]), idle, time.process_time()

    def update(self, now: float) -> float:
        if now < self.next_t or self.prev is None:
            return self.scale
        self.next_t = now + BUSY_PERIOD_S
        cur = self._read()
        if cur is None:
            return self.scale
        d_total, d_idle, d_own = cur[0] - self.prev[0], cur[1] - self.prev[1], cur[2] - self.prev[2]
        self.prev = cur
        if d_total <= 0:
            return self.scale
        free = (d_idle + d_own / self.tick_s) / d_total     # the monitor's own use counts as free
        if self.scale < 1.0:
            self.throttled_s += BUSY_PERIOD_S
        self.scale = next_rate_scale(self.scale, min(1.0, free), self.min_scale)
        self.min_seen = min(self.min_seen, self.scale)
        return self.scale


def yield_cpu(tids: list[int] | None = None) -> str:
    """Give the monitor's working threads the lowest priority, niceness ``MONITOR_NICE`` (19):
    against a busy operator thread such a thread keeps ~1.5 % of a core (CFS weights 15 vs 1024), so
    on a machine the graph saturates the monitor's keep-latest slots skip more instead of the
    operators losing throughput, and it still makes progress. ``tids`` (default: the calling thread)
    are the Rerun SDK's threads (encoding, batching, the sink) and the logging thread (decoding,
    mapping). The main thread, which only waits for the stop signal, and Zenoh's receive threads,
    which only put samples into slots, keep normal priority: so a stop is handled at once and
    publishers never see a slow subscriber. (``SCHED_IDLE`` and niceness for every thread were
    tried: the stop then missed the launcher's 15 s deadline while other processes kept the
    machine busy.) Returns what was applied."""
    try:
        for tid in tids if tids is not None else [0]:
            os.setpriority(os.PRIO_PROCESS, tid, MONITOR_NICE)   # Linux: per thread
        return f"nice {MONITOR_NICE}"
    except OSError:
        return "normal priority"


def normal_priority(all_threads: bool = False) -> None:
    """Back to niceness 0: the calling thread, or every thread of the process (at stop, so the final
    flush and the .rrd's close do not wait behind a still busy machine). Needs root (or RLIMIT_NICE);
    else stays niced. Best effort."""
    for tid in thread_ids() if all_threads else [0]:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, 0)
        except OSError:
            pass

