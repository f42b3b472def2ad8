"""The machine's load, printed by every benchmark next to its figures (a shared machine is noisy)."""

from __future__ import annotations

import os
import subprocess


def machine_load() -> dict:
    """The load averages and ``uptime`` line of the machine, and its CPU count."""
    la = os.getloadavg()
    try:
        up = subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        up = ""
    return {"loadavg": [round(x, 2) for x in la], "cpus": os.cpu_count(), "uptime": up}


def load_line(tag: str, m: dict | None = None) -> str:
    """``load <tag>: 1.02 0.80 0.55 (1/5/15 min) on 2 CPUs  [uptime]``."""
    m = m or machine_load()
    la = m["loadavg"]
    return f"load {tag}: {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} (1/5/15 min) on {m['cpus']} CPUs  [{m['uptime']}]"
