"""What a per-scene result cache of an evaluation is keyed on besides the scene and the parameters."""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

CODE_PACKAGES = ("geometry", "operators", "sim", "evaluation")   # what a cached row depends on


def code_digest() -> str:
    """SHA-1 (16 hex digits) of the source of every loaded module of ``CODE_PACKAGES``: a cached row
    is reused only by the code that computed it, so a changed detector with unchanged parameters
    computes its rows again."""
    h = hashlib.sha1()
    for name in sorted(sys.modules):
        if name.split(".")[0] not in CODE_PACKAGES:
            continue
        path = getattr(sys.modules[name], "__file__", None)
        if path and path.endswith(".py"):
            h.update(name.encode())
            h.update(Path(path).read_bytes())
    return h.hexdigest()[:16]
