"""Hem elements on the cloth's outline under a realistic structured-light sensor, and the figures
that measure it (evaluation.hems.outline, evaluation.sim.sensor)."""

import numpy as np

from evaluation.hems.outline import chance_share, element_outline_share, outline_mask
from evaluation.sim.sensor import depth_statistics
from operators.hems.core import HemParams, extract_hem_elements
from sim import noise

K = np.array([[570.0, 0, 319.5], [0, 570.0, 239.5], [0, 0, 1]])


def tilted_table_with_layer(layer_m=0.003, tilt=0.2):
    """A table 1.1 m away turned about the image x axis (1/z linear in v), with a 0.3 x 0.4 m
    single layer (u 200..459, v 150..329) lying on it."""
    v, u = np.mgrid[0:480, 0:640].astype(np.float64)
    z = 1.0 / (1.0 / 1.1 * (1.0 + tilt * (v - 239.5) / 570.0))
    cloth = (u >= 200) & (u < 460) & (v >= 150) & (v < 330)
    return np.where(cloth, z - layer_m, z).astype(np.float32), cloth


def scene_of(cloth, depth):
    uv = np.full(cloth.shape + (2,), np.nan, np.float32)
    vs, us = np.nonzero(cloth)
    uv[vs, us, 0] = (us - 200) / 260.0
    uv[vs, us, 1] = (vs - 150) / 180.0
    return {"cloth_mask": cloth, "uv": uv, "depth_m": depth, "depth_clean_m": depth, "K": K}


def test_elements_of_a_single_layer_lie_on_its_outline_under_realistic_noise():
    clean, cloth = tilted_table_with_layer()
    rng = np.random.default_rng(5)
    depth = noise.structured_light(clean, np.zeros_like(clean), np.ones(clean.shape, bool), rng)
    sc = scene_of(cloth, clean)
    size = (0.5, 0.35)
    layer = extract_hem_elements(depth, K, HemParams())
    on, n = element_outline_share(sc, layer.pixels, size)
    assert n >= 40 and on / n >= 0.7, (on, n)
    plane = extract_hem_elements(depth, K, HemParams(cloth_mask="plane", jump_threshold_m=0.004))
    on_p, n_p = element_outline_share(sc, plane.pixels, size)
    assert on_p / max(n_p, 1) < on / n                      # the per-pixel margin sees noise as cloth
    c_on, c_n = chance_share(sc, size)
    assert c_on / c_n < 0.6


def test_outline_includes_a_flap_edge_where_the_material_jumps():
    clean, cloth = tilted_table_with_layer()
    sc = scene_of(cloth, clean)
    sc["uv"][200:260, 300:360] = 0.02                        # a flap: material from elsewhere on top
    edge = outline_mask(sc, (0.5, 0.35))
    assert edge[150, 300] and edge[199, 330] and edge[230, 299]
    assert not edge[230, 250]


def test_sensor_statistics_see_the_tilt_the_steps_and_the_layer():
    clean, _ = tilted_table_with_layer(0.004)
    depth = noise.structured_light(clean, np.zeros_like(clean), np.ones(clean.shape, bool), np.random.default_rng(2))
    s = depth_statistics(np.round(depth * 1e3) / 1e3)
    assert abs(s["tilt_proxy"] - 0.2) < 0.03
    assert 2.5 < s["step_mm_at_1m"] < 3.3                    # 1/8 px of f b = 42.75 px m: 2.9 mm
    assert 2.0 < s["edge_mm"] < 6.0
    assert 0.5 < s["lowfreq_rms_mm"] < 2.0 and s["change_rate"] < 0.3
