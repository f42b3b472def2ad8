"""Cloth specifications for the MuJoCo 4 flex cloth (a 2-D ``flexcomp`` grid).

The cloth is a triangulated grid of ``count_x * count_y`` point masses joined by MuJoCo's 2-D shell
elasticity (``elastic2d="both"``: membrane stretching + discrete-shell bending) with bending plasticity
(``yield="0 eps"``): a hinge bent beyond an outer-fibre strain ``eps`` keeps part of its bend, so creases
made while crumpling stay after the cloth settles (DESIGN.md, "MuJoCo 4.0 flex cloth").

Material coordinates: vertex ``k`` of the grid is ``(ix, iy) = divmod(k, count_y)`` (MuJoCo's flexcomp
grid order, y fastest); its material coordinate on the flat cloth is ``u = ix / (count_x - 1)``,
``v = iy / (count_y - 1)``, so ``(u * size_x_m, v * size_y_m)`` is the point's position on the flat cloth.
Corner ids: 0 at (u, v) = (0, 0), 1 at (1, 0), 2 at (1, 1), 3 at (0, 1). Adjacent corners are
(0, 1), (1, 2), (2, 3), (3, 0); diagonal ones (0, 2), (1, 3). Edge (0, 1) is the ``size_x_m`` edge.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class ClothSpec:
    """One cloth: flat size, grid resolution and material.

    Choices where no source fixes them: masses are typical terry-towel weights (~400-500 g/m^2);
    ``bend_yield_strain`` 1e-2 with ``thickness_m`` 1e-3 makes hinges yield beyond a curvature change of
    20 1/m (bend radius 5 cm): folds tighter than that leave creases. Measured on a hand towel dropped
    into a bin: with 2e-3 (and damping 1e-3 s) every hinge yields and the pile keeps flowing flat at
    ~2 cm/s mean; with 1e-2 and Rayleigh damping 1e-2 s it comes to rest (mean creep < 3 mm/s) as a
    higher, crumpled pile.
    """

    name: str
    size_x_m: float
    size_y_m: float
    count_x: int = 20
    count_y: int = 32
    mass_kg: float = 0.1
    young_pa: float = 1e6
    poisson: float = 0.2
    thickness_m: float = 1e-3
    bend_yield_strain: float = 1e-2
    damping_s: float = 1e-2
    radius_m: float = 0.003
    friction: float = 0.8

    @property
    def spacing_m(self) -> tuple[float, float]:
        return (self.size_x_m / (self.count_x - 1), self.size_y_m / (self.count_y - 1))

    @property
    def n_vertices(self) -> int:
        return self.count_x * self.count_y

    @property
    def area_m2(self) -> float:
        return self.size_x_m * self.size_y_m

    def with_grid(self, count_x: int, count_y: int) -> "ClothSpec":
        """Same cloth at another grid resolution (tests use tiny grids)."""
        return replace(self, count_x=count_x, count_y=count_y)


CLOTHS: dict[str, ClothSpec] = {
    "hand_towel": ClothSpec("hand_towel", 0.30, 0.50, 20, 32, mass_kg=0.10),
    "bath_towel": ClothSpec("bath_towel", 0.50, 0.90, 20, 32, mass_kg=0.35),
    "shirt": ClothSpec("shirt", 0.60, 0.60, 26, 26, mass_kg=0.20),
}


def cloth_spec(name: str, grid: tuple[int, int] | None = None) -> ClothSpec:
    spec = CLOTHS[name]
    return spec.with_grid(*grid) if grid else spec


WIDE_HAND_TOWEL_SIZE_M = ((0.25, 0.45), (0.35, 0.70))   # x, y ranges of a wide hand towel
WIDE_SIZE_SCALE = (0.80, 1.25)      # other cloths: each side scaled by this
WIDE_GRID_SCALE = (0.70, 1.05)      # grid counts scaled by this (other mesh sizes)
WIDE_YOUNG_PA = (4e5, 2.5e6)        # log-uniform
WIDE_BEND_YIELD = (0.6e-2, 1.6e-2)  # log-uniform
WIDE_AREAL_SCALE = (0.8, 1.25)      # mass per area scaled by this


def randomize_cloth(spec: ClothSpec, rng: np.random.Generator) -> ClothSpec:
    """``spec`` with size, grid, stiffness and weight drawn over the wide ranges above (``laundry sim
    generate --randomize wide``): a hand towel 25-45 x 35-70 cm, other cloths each side x0.80-1.25;
    grid counts x0.70-1.05 (at least 8); Young's modulus 0.4-2.5 MPa and bending yield strain
    0.6-1.6 % log-uniform; mass per area x0.8-1.25. The name stays (results group by cloth type)."""
    if spec.name == "hand_towel":
        sx, sy = (rng.uniform(*r) for r in WIDE_HAND_TOWEL_SIZE_M)
    else:
        sx, sy = spec.size_x_m * rng.uniform(*WIDE_SIZE_SCALE), spec.size_y_m * rng.uniform(*WIDE_SIZE_SCALE)
    g = rng.uniform(*WIDE_GRID_SCALE)
    cx, cy = (max(8, int(round(c * g))) for c in (spec.count_x, spec.count_y))
    areal = spec.mass_kg / spec.area_m2 * rng.uniform(*WIDE_AREAL_SCALE)
    young = float(np.exp(rng.uniform(*np.log(WIDE_YOUNG_PA))))
    bend = float(np.exp(rng.uniform(*np.log(WIDE_BEND_YIELD))))
    return replace(spec, size_x_m=float(sx), size_y_m=float(sy), count_x=cx, count_y=cy,
                   mass_kg=float(areal * sx * sy), young_pa=young, bend_yield_strain=bend)


def material_uv(spec: ClothSpec) -> np.ndarray:
    """(V, 2) material coordinates in [0, 1] of every grid vertex (see module docstring)."""
    ix, iy = np.divmod(np.arange(spec.n_vertices), spec.count_y)
    return np.stack([ix / (spec.count_x - 1), iy / (spec.count_y - 1)], axis=1).astype(np.float32)


def corner_vertex_ids(spec: ClothSpec) -> np.ndarray:
    """Vertex ids of corners 0..3 at (u, v) = (0, 0), (1, 0), (1, 1), (0, 1)."""
    ny = spec.count_y
    nx = spec.count_x
    return np.array([0, (nx - 1) * ny, (nx - 1) * ny + ny - 1, ny - 1])


def border_distance_m(spec: ClothSpec, uv: np.ndarray) -> np.ndarray:
    """Distance on the flat cloth from material coordinates ``uv`` (..., 2) to the nearest border."""
    du = np.minimum(uv[..., 0], 1.0 - uv[..., 0]) * spec.size_x_m
    dv = np.minimum(uv[..., 1], 1.0 - uv[..., 1]) * spec.size_y_m
    return np.minimum(du, dv)


def flexcomp_xml(spec: ClothSpec, pos: np.ndarray, quat_wxyz: np.ndarray) -> str:
    """The ``<flexcomp>`` element of the cloth, centred at ``pos``, rotated by ``quat_wxyz``."""
    sx, sy = spec.spacing_m
    p = " ".join(f"{x:.6f}" for x in pos)
    q = " ".join(f"{x:.8f}" for x in quat_wxyz)
    return f"""
    <flexcomp name="cloth" type="grid" dim="2" count="{spec.count_x} {spec.count_y} 1"
              spacing="{sx:.6f} {sy:.6f} 0.01" pos="{p}" quat="{q}" mass="{spec.mass_kg}"
              radius="{spec.radius_m}" rgba="0.8 0.3 0.3 1">
      <contact condim="3" solref="0.01 1" selfcollide="auto" friction="{spec.friction}"/>
      <elasticity young="{spec.young_pa}" poisson="{spec.poisson}" thickness="{spec.thickness_m}"
                  damping="{spec.damping_s}" elastic2d="both" yield="0 {spec.bend_yield_strain}"/>
    </flexcomp>"""
