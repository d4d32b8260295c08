"""Field oracles: the cut field on a cube against the Gaussian kinematic formula
(../shared/reference/grf-excursion-sets.md): V_V, S_V and chi of the excursion set."""

import numpy as np
import pytest
from scipy.stats import norm

from bonepipe import randomfield
from bonepipe.morphometry import voxel as voxel_morphometry
from bonepipe.stages.iso import extract_isosurface

L_VOX = 16  # wavelength in voxels, as in the reference measurements
N_GRID = 256
H = 0.1  # mm


@pytest.fixture(scope="module")
def cube_field():
    L = L_VOX * H
    q, theta = randomfield.wave_vectors(2000, L, seed=randomfield.bone_seed(3, "oracle"))
    G = randomfield.field_grid(np.zeros(3), (N_GRID,) * 3, H, q, theta, threads=2)
    return G, L


def box_euler(u: float, a: float, L: float) -> float:
    """E[chi] of {G > u} in the box [0, a]^3 (solid touching the faces counts)."""
    lam = (2 * np.pi / L) ** 2 / 3
    e = np.exp(-u * u / 2)
    chi_v = lam**1.5 * (u * u - 1) * e / (4 * np.pi**2)
    return (
        (1 - norm.cdf(u))
        + 3 * a * np.sqrt(lam) * e / (2 * np.pi)
        + 3 * a**2 * lam * u * e / (2 * np.pi) ** 1.5
        + a**3 * chi_v
    )


@pytest.mark.parametrize("u", [-0.5, 0.0, 0.5])
def test_volume_fraction(cube_field, u):
    G, _ = cube_field
    assert float((G > u).mean()) == pytest.approx(1 - norm.cdf(u), rel=0.03)


@pytest.mark.slow
@pytest.mark.parametrize("u", [-0.5, 0.0, 0.5])
def test_surface_density(cube_field, u):
    G, L = cube_field
    mesh = extract_isosurface(G, np.zeros(3), H, u)
    side = (N_GRID - 1) * H
    c = mesh.triangles_center
    interior = np.all((c > 1e-6) & (c < side - 1e-6), axis=1)  # not the faces closing the box
    s_v = mesh.area_faces[interior].sum() / side**3
    assert s_v == pytest.approx(2.309 * np.exp(-u * u / 2) / L, rel=0.03)


@pytest.mark.parametrize("u", [-0.5, 0.0, 0.5])
def test_euler_characteristic(cube_field, u):
    G, L = cube_field
    chi = voxel_morphometry.euler_characteristic(G > u)  # 26-connected solid, as BoneJ
    expected = box_euler(u, N_GRID * H, L)
    assert chi == pytest.approx(expected, rel=0.10)
