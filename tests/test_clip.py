"""Stage clip (bonepipe.stages.clip): the iso-surface solid cut by the anchor surface."""

import numpy as np
import pytest
from manifold3d import Manifold

from bonepipe import randomfield
from bonepipe.mesh.convert import from_manifold
from bonepipe.stages.clip import clip_to_bone
from bonepipe.stages.iso import extract_isosurface


@pytest.fixture(scope="module")
def cube_solid():
    q, theta = randomfield.wave_vectors(500, 0.75, seed=11)
    G = randomfield.field_grid(np.zeros(3), (60, 60, 60), 0.2, q, theta)
    return extract_isosurface(G, np.zeros(3), 0.2, randomfield.iso_level(0.5))


def test_clip_to_sphere_keeps_largest_piece_and_flags_anchor(cube_solid):
    ball = from_manifold(Manifold.sphere(4.0, 64).translate([5.9, 5.9, 5.9]))
    cut, flags, info = clip_to_bone(cube_solid, ball, band_min_faces=12_000_000, bone="ball")
    assert cut.is_watertight and cut.volume > 0
    assert info["n_components"] >= 1
    assert cut.volume == pytest.approx(info["volume_kept_mm3"])
    assert 0.4 < cut.volume / ball.volume < 0.6
    # flagged vertices lie on the sphere of radius 4
    r = np.linalg.norm(cut.vertices[flags] - 5.9, axis=1)
    assert flags.any() and np.allclose(r, 4.0, atol=0.02)
    assert np.all(np.linalg.norm(cut.vertices - 5.9, axis=1) <= 4.0 + 1e-3)
    # fewer faces than band_min_faces: the whole Boolean
    assert info["boolean"]["path"] == "whole (small surface)"
    assert info["boolean"]["input_faces"] == len(cube_solid.faces)


def test_clip_rejects_a_solid_outside_the_bone(cube_solid):
    far = from_manifold(Manifold.sphere(1.0, 32).translate([50.0, 50.0, 50.0]))
    with pytest.raises(ValueError, match="far: the trabecular solid does not meet the bone interior"):
        clip_to_bone(cube_solid, far, band_min_faces=12_000_000, bone="far")
