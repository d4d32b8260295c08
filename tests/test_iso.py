"""Stage iso (bonepipe.stages.iso) and bonepipe.mesh.contour: the closed surface G = xi (Eq. 2)."""

import numpy as np
import pytest

from bonepipe import randomfield
from bonepipe.mesh.contour import contour_surface, padded_grid
from bonepipe.stages.iso import extract_isosurface


@pytest.fixture(scope="module")
def cube_field():
    q, theta = randomfield.wave_vectors(500, 0.75, seed=11)
    G = randomfield.field_grid(np.zeros(3), (60, 60, 60), 0.2, q, theta)
    return G, q, theta


@pytest.mark.parametrize("D", [0.3, 0.5])
def test_iso_surface_closed_with_expected_volume(cube_field, D):
    # at 0.2 mm (3.75 samples per 0.75 mm wavelength) marching cubes cuts the corners of the
    # convex solid blobs of a D < 0.5 cut (measured: 0.255 for D = 0.3), so check on a 0.1 mm grid
    _, q, theta = cube_field
    G = randomfield.field_grid(np.zeros(3), (100, 100, 100), 0.1, q, theta, threads=2)
    mesh = extract_isosurface(G, np.zeros(3), 0.1, randomfield.iso_level(D))
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    box = (99 * 0.1) ** 3
    assert mesh.volume / box == pytest.approx(D, abs=0.02)


def test_iso_surface_from_a_padded_fortran_grid_is_the_same(cube_field):
    # the iso rule pads the grid once, in Fortran order, and contours it without a copy
    G, _, _ = cube_field
    level = randomfield.iso_level(0.3)
    a = extract_isosurface(G.copy(), np.zeros(3), 0.2, level)
    padded = padded_grid(G)
    assert padded.flags.f_contiguous and padded.shape == tuple(n + 2 for n in G.shape)
    b = extract_isosurface(padded, np.full(3, -0.2), 0.2, level, pad=False)
    assert np.array_equal(a.faces, b.faces)
    assert np.allclose(a.vertices, b.vertices, rtol=0, atol=1e-12)


def test_contour_surface_is_the_stage_surface_and_says_closed(cube_field):
    G, _, _ = cube_field
    level = randomfield.iso_level(0.5)
    mesh, closed = contour_surface(G.copy(), np.zeros(3), 0.2, level)
    stage = extract_isosurface(G.copy(), np.zeros(3), 0.2, level)
    assert closed
    assert np.array_equal(mesh.faces, stage.faces) and np.array_equal(mesh.vertices, stage.vertices)
    with pytest.raises(ValueError, match="below the outside value"):
        contour_surface(G, np.zeros(3), 0.2, randomfield.OUTSIDE_VALUE - 1.0)


def test_iso_surface_area_density_matches_excursion_theory():
    # S_V = 2.309 exp(-u^2/2) / L (grf-excursion-sets.md); fine grid for marching cubes accuracy
    L = 2.0
    q, theta = randomfield.wave_vectors(2000, L, seed=5)
    n, h = 100, 0.1
    G = randomfield.field_grid(np.zeros(3), (n, n, n), h, q, theta, threads=2)
    for u in (-0.5, 0.0, 0.5):
        mesh = extract_isosurface(G, np.zeros(3), h, u)
        side = (n - 1) * h
        # remove the closing faces on the box boundary (they lie on the box faces)
        c = mesh.triangles_center
        interior = np.all((c > 1e-6) & (c < side - 1e-6), axis=1)
        s_v = mesh.area_faces[interior].sum() / side**3
        assert s_v == pytest.approx(2.309 * np.exp(-u * u / 2) / L, rel=0.03)
