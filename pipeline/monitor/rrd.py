"""Reading back what the monitor wrote: which archetypes each entity of an .rrd holds (tests, checks)."""

from __future__ import annotations

from pathlib import Path

import rerun as rr


def archetypes_by_entity(path: str | Path) -> dict[str, set[str]]:
    """{entity path: {archetype short name}} of the first recording in an .rrd, e.g.
    ``{"/laundry/camera/depth": {"DepthImage", "Pinhole", "Transform3D"}}``."""
    schema = rr.chunk.RrdReader(str(path)).stream().collect().schema()
    out: dict[str, set[str]] = {}
    for col in schema.component_columns():
        if col.is_property or not col.archetype:
            continue
        out.setdefault(col.entity_path, set()).add(col.archetype.rsplit(".", 1)[-1])
    return out


def has_blueprint(path: str | Path) -> bool:
    return bool(rr.chunk.RrdReader(str(path)).blueprints())
