"""Sensor noise models: statistics within the documented model (sim/noise.py)."""

import numpy as np

from geometry.camera import pixel_rays
from sim import noise
from sim.geometry import box_vertices, merge_convex_parts
from sim.render import Renderer
from sim.camera import PROFILES


def test_structured_light_noise_grows_with_depth_squared_and_is_quantised():
    p = noise.StructuredLightParams.ideal()
    rng = np.random.default_rng(0)
    fb = p.focal_px * p.baseline_m
    for z in (1.0, 2.0, 3.0):
        clean = np.full((200, 200), z, np.float32)
        out = noise.structured_light(clean, np.zeros_like(clean), np.ones(clean.shape, bool), rng, p)
        assert np.isfinite(out).all()
        # every value sits on the 1/8 px disparity grid
        k = fb / out.astype(np.float64) / p.disparity_step_px
        assert np.allclose(k, np.round(k), atol=1e-3)
        sigma_model = z**2 / fb * np.hypot(p.sigma_disparity_px, p.disparity_step_px / np.sqrt(12))
        sigma = float(np.std(out - clean))
        assert 0.8 * sigma_model < sigma < 1.2 * sigma_model, (z, sigma, sigma_model)
    # Khoshelham & Elberink's figure: ~4 cm random error at 5 m (noise and quantisation)
    assert 0.03 < 25 / fb * np.hypot(p.sigma_disparity_px, p.disparity_step_px / np.sqrt(12)) < 0.05


def test_realistic_structured_light_is_correlated_distorted_and_keeps_a_layer_step():
    """The default (realistic) xtion: on a flat plane at 1.1 m the values change between horizontal
    neighbours on few pixels (correlated noise: quantisation bands, as on real Kinect images), a
    smooth distortion of about a millimetre remains after a plane fit, and a 3 mm cloth layer is a
    step seen on average."""
    rng = np.random.default_rng(3)
    clean = np.full((240, 320), 1.1, np.float32)
    clean[80:160, 100:220] -= 0.003
    out = noise.structured_light(clean, np.zeros_like(clean), np.ones(clean.shape, bool), rng)
    assert np.isfinite(out).all()
    table = np.ones(clean.shape, bool)
    table[70:170, 90:230] = False
    pair = table[:, 1:] & table[:, :-1]
    change = np.mean((out[:, 1:] != out[:, :-1])[pair])
    ideal = noise.structured_light(clean, np.zeros_like(clean), np.ones(clean.shape, bool), rng,
                                   noise.StructuredLightParams.ideal())
    change_ideal = np.mean((ideal[:, 1:] != ideal[:, :-1])[pair])
    assert change < 0.6 * change_ideal, (change, change_ideal)
    step = np.mean(out[table]) - np.mean(out[90:150, 110:210])
    assert 0.0015 < step < 0.0045, step
    field = noise.distortion_field((240, 320), np.random.default_rng(0))
    assert abs(np.std(field) - 1.0) < 1e-6
    assert np.std(np.diff(field, axis=0)) < 0.1              # smooth down the image


def test_structured_light_drops_grazing_and_unlit_pixels_and_out_of_range():
    rng = np.random.default_rng(1)
    clean = np.full((100, 100), 1.5, np.float32)
    inc = np.zeros_like(clean)
    inc[:, :50] = np.deg2rad(85)
    lit = np.ones(clean.shape, bool)
    lit[:10] = False
    out = noise.structured_light(clean, inc, lit, rng)
    assert np.isnan(out[:, :50]).all() and np.isnan(out[:10]).all()
    assert np.isfinite(out[10:, 50:]).all()
    assert np.isnan(noise.structured_light(np.full((4, 4), 0.5, np.float32), np.zeros((4, 4)),
                                           np.ones((4, 4), bool), rng)).all()


def test_tof_range_noise_one_percent_and_flying_pixels_only_at_edges():
    p = noise.ToFParams()
    rng = np.random.default_rng(2)
    H, W = 171, 224
    K = PROFILES["picoflexx"].K
    ray_norm = np.linalg.norm(pixel_rays(K, W, H, np.float32), axis=-1)
    clean = np.full((H, W), 0.6, np.float32)
    clean[:, W // 2:] = 0.9                      # a 30 cm depth step down the middle
    out = noise.tof(clean, ray_norm, np.zeros_like(clean), rng, p)
    interior = np.ones((H, W), bool)
    interior[:, W // 2 - 2: W // 2 + 2] = False
    rel = (out[interior] - clean[interior]) / clean[interior]
    assert 0.009 < np.std(rel) < 0.011
    edge = out[:, W // 2 - 1: W // 2 + 1]
    mid = (edge > 0.65) & (edge < 0.85)          # values between the two surfaces: flying pixels
    assert 0.2 < mid.mean() < 0.6
    assert ((out[interior] > 0.65) & (out[interior] < 0.85)).mean() < 1e-3


def test_projector_shadow_band_beside_a_box():
    """A 20 cm box on the floor seen from 1.2 m: the projector (75 mm along camera +x) leaves a band
    of unlit floor on the box's -x side (image left), none on its +x side."""
    parts = [box_vertices([0, 0, -0.05], [2, 2, 0.05]), box_vertices([0, 0, 0.1], [0.1, 0.1, 0.1])]
    v, f = merge_convex_parts(parts)
    r = Renderer(v, f, None, None)
    prof = PROFILES["xtion"]
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])       # looking straight down, image x = world x
    T[:3, 3] = [0, 0, 1.2]
    res = r.render(prof.K, T, prof.width, prof.height)
    proj = T[:3, 3] + T[:3, 0] * 0.075
    lit = r.visible_from(proj, res.points_world)
    row = prof.height // 2
    top_px = np.nonzero(res.depth_m[row] < 1.05)[0]
    left, right = top_px.min(), top_px.max()
    assert (~lit[row, left - 20: left]).sum() >= 5      # shadow band, roughly 0.2 * 0.075 / 1.0 m wide
    assert lit[row, right + 1: right + 20].all()
