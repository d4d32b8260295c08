"""Stage prepare (bonepipe.stages.prepare): outer, inner and anchor cortical surfaces; and the shape
measures the shape rule computes from them (bonepipe.resources.shape)."""

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold

from bonepipe.io.mesh import load_mesh
from bonepipe.mesh.convert import from_manifold
from bonepipe.mesh.intersect import self_intersecting_faces
from bonepipe.mesh.offset import inner_cortical_surface
from bonepipe.resources.shape import bone_shape, largest_slab_area_fraction, posterior_volume_fraction
from bonepipe.stages.prepare import prepare_bone


def sphere(r, n=96):
    return from_manifold(Manifold.sphere(r, n))


def test_inner_surface_of_sphere_is_offset_by_thickness():
    outer, inner, _, info = prepare_bone(sphere(5.0), thickness_mm=0.25, bone="ball")
    r_inner = np.linalg.norm(inner.vertices, axis=1)
    r_outer = np.linalg.norm(outer.vertices, axis=1)
    assert np.allclose(r_outer - r_inner, 0.25, atol=1e-3)
    assert info["shell_volume_over_area_thickness"] == pytest.approx(1 - 0.25 / 5.0, rel=0.01)
    assert len(self_intersecting_faces(inner)) == 0


def test_anchor_is_the_offset_by_half_the_thickness():
    outer, _, anchor, info = prepare_bone(sphere(5.0), thickness_mm=0.25, bone="ball")
    assert info["anchor_depth_mm"] == 0.125
    expected = inner_cortical_surface(outer, 0.125, "ball")
    assert np.array_equal(anchor.faces, expected.faces)
    assert np.array_equal(anchor.vertices, expected.vertices)
    r = np.linalg.norm(anchor.vertices, axis=1)
    assert np.allclose(np.linalg.norm(outer.vertices, axis=1) - r, 0.125, atol=1e-3)


def test_posterior_volume_fraction_is_the_volume_behind_the_plane():
    # render draws what lies at y <= the outer box's centre; the shape rule records that share of TV
    outer, inner, _, _ = prepare_bone(sphere(5.0), thickness_mm=0.25, bone="ball")
    assert bone_shape(outer, inner)["posterior_volume_fraction"] == pytest.approx(0.5, abs=1e-3)
    box = from_manifold(Manifold.cube([4.0, 10.0, 2.0]))  # y from 0 to 10
    assert posterior_volume_fraction(box, 2.5) == pytest.approx(0.25)
    assert posterior_volume_fraction(box, -1.0) == 0.0
    assert posterior_volume_fraction(box, 11.0) == pytest.approx(1.0)


def test_largest_slab_area_fraction_of_a_box():
    # a 4 x 4 x 10 mm box in 2.5 mm slabs: the bottom slab holds the bottom face (16 of 192 mm^2)
    # and its share of the sides (40 mm^2 of the 160 mm^2 by face centroids, near enough)
    box = from_manifold(Manifold.cube([4.0, 4.0, 10.0]).refine_to_length(0.5))
    share = largest_slab_area_fraction(box, 2.5)
    assert share == pytest.approx((16 + 40) / 192, abs=0.02)
    assert largest_slab_area_fraction(box, 100.0) == pytest.approx(1.0)
    outer, inner, _, _ = prepare_bone(sphere(5.0), thickness_mm=0.25, bone="ball")
    assert 0 < bone_shape(outer, inner)["slab_area_fraction"] <= 1
    with pytest.raises(ValueError):
        largest_slab_area_fraction(box, 0.0)


def test_prepare_orients_outward_and_converts_metres(tmp_path):
    m = sphere(0.005)  # 5 mm in metres
    m.invert()
    path = tmp_path / "b.stl"
    m.export(path)
    loaded = load_mesh(path, "m")
    outer, inner, _, _ = prepare_bone(loaded, thickness_mm=0.25, bone="ball")
    assert outer.volume == pytest.approx(4 / 3 * np.pi * 125, rel=0.01)
    assert inner.volume < outer.volume


def test_prepare_rejects_open_surface_naming_bone():
    m = sphere(5.0)
    holed = trimesh.Trimesh(m.vertices, m.faces[10:], process=False)
    with pytest.raises(ValueError, match="rib_L3: outer surface is not closed"):
        prepare_bone(holed, thickness_mm=0.25, bone="rib_L3")


def test_too_thin_bone_is_a_clear_error():
    plate = from_manifold(Manifold.cube([10, 10, 0.3], center=True))
    with pytest.raises(ValueError, match="plate"):
        prepare_bone(plate, thickness_mm=0.25, bone="plate")
