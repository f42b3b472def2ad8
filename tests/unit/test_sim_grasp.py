"""Physics grasp check: two adjacent towel corners cover ~1, two diagonal corners clearly less."""

import numpy as np
import pytest

from sim.cloth import cloth_spec, corner_vertex_ids
from sim.dataset import make_sample
from sim.grasp import check_grasp
from sim.physics import ClothSim

GRID = (8, 12)


@pytest.fixture(scope="module")
def flat_towel_on_table():
    """A flat hand towel lying on a table (the empty table scene plus a flat cloth state)."""
    sample, _ = make_sample("table", "none", 4)
    meta = dict(sample.meta)
    spec = cloth_spec("hand_towel", GRID)
    sim = ClothSim(sample.scene, spec)
    sim.place_flat(sample.scene.drop_center_world + [0, 0, 0.004], 0.4)
    meta["cloth"] = spec.__dict__
    arrays = {"mesh_vertices": sim.vertices(), "mesh_faces": sim.faces, "plastic": sim.plastic_state()}
    return arrays, meta, spec


def _down(p):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down
    T[:3, 3] = p
    return T


def test_two_corner_grasp_coverage(flat_towel_on_table):
    arrays, meta, spec = flat_towel_on_table
    c = arrays["mesh_vertices"][corner_vertex_ids(spec)]
    adjacent = check_grasp((arrays, meta), np.stack([_down(c[0]), _down(c[1])]))
    diagonal = check_grasp((arrays, meta), np.stack([_down(c[0]), _down(c[2])]))
    assert adjacent.lifted and adjacent.fabric_held and diagonal.lifted
    assert adjacent.coverage > 0.85, adjacent.coverage
    assert diagonal.coverage < adjacent.coverage - 0.2, (adjacent.coverage, diagonal.coverage)
    assert abs(adjacent.width_m - spec.size_x_m) < 0.05


def test_grasp_off_cloth_holds_nothing(flat_towel_on_table):
    arrays, meta, spec = flat_towel_on_table
    c = arrays["mesh_vertices"][corner_vertex_ids(spec)]
    out = check_grasp((arrays, meta), _down(c[0] + [0.0, 0.0, 0.05]))
    assert out.reason == "off_cloth" and not out.lifted and not out.fabric_held
    one = check_grasp((arrays, meta), _down(c[1]))
    assert one.lifted and one.fabric_held and one.held_fraction > 0.98
