"""Stage prepare (bonepipe.stages.prepare): outer, inner and anchor cortical surfaces; and the shape
measures the shape rule computes from them (bonepipe.resources.shape)."""

import logging

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold

import bonepipe.stages.prepare as prepare_stage
from bonepipe.errors import BoneError
from bonepipe.io.mesh import load_mesh
from bonepipe.mesh.convert import from_manifold
from bonepipe.mesh.intersect import self_intersecting_faces
from bonepipe.mesh.offset import drop_sliver_components, inner_cortical_surface, isotropic_remesh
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


def with_slivers(mesh):
    """``mesh`` with two zero-volume slivers beside it: two coincident triangles wound oppositely, and a closed
    tetrahedron of 0.1 mm (as sternum_body of the real torso carries)."""
    n = len(mesh.vertices)
    pair = np.array([[20.0, 0.0, 0.0], [20.3, 0.0, 0.0], [20.0, 0.3, 0.1]])
    tetra = np.array([[0.0, 20.0, 0.0], [0.1, 20.0, 0.0], [0.0, 20.1, 0.0], [0.0, 20.0, 0.1]])
    tetra_faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # outward
    vertices = np.vstack([mesh.vertices, pair, tetra])
    faces = np.vstack([mesh.faces, [[n, n + 1, n + 2], [n, n + 2, n + 1]], tetra_faces + n + 3])
    return trimesh.Trimesh(vertices, faces, process=False)


def test_zero_volume_slivers_open_the_remesher_and_prepare_removes_them(caplog):
    ball = sphere(5.0)
    m = with_slivers(ball)
    assert m.is_watertight and len(m.split(only_watertight=False)) == 3
    # the cause of sternum_body's failure: the remesher keeps one of two coincident triangles
    with pytest.raises(ValueError, match="ball: isotropic remeshing opened the surface"):
        isotropic_remesh(m, 0.3, bone="ball")
    with caplog.at_level(logging.INFO, logger="bonepipe"):
        outer, inner, _, info = prepare_bone(m, thickness_mm=0.25, bone="ball")
    assert "removed 2 sliver components (6 faces" in caplog.text
    assert info["sliver_components_removed"] == 2
    assert info["outer"]["n_components"] == info["inner"]["n_components"] == 1
    assert np.array_equal(outer.faces, ball.faces) and np.allclose(outer.vertices, ball.vertices)
    assert info["shell_volume_over_area_thickness"] == pytest.approx(1 - 0.25 / 5.0, rel=0.01)


def test_sliver_removal_keeps_the_largest_component_and_real_pieces():
    tiny = trimesh.creation.icosphere(subdivisions=1, radius=0.1)  # 0.004 mm^3: below the 0.065 mm^3 ball
    alone, n = drop_sliver_components(tiny, 0.25)
    assert alone is tiny and n == 0
    two = trimesh.util.concatenate([sphere(5.0), sphere(1.0).apply_translation([10.0, 0.0, 0.0])])
    kept, n = drop_sliver_components(two, 0.25)
    assert kept is two and n == 0


def test_prepare_offsets_the_given_surface_if_remeshing_fails(monkeypatch, caplog):
    calls = []

    def first_try_folds(outer, thickness_mm, bone, **kw):
        calls.append(kw)
        if kw.get("max_repair_fraction") == 0.0:
            raise BoneError(f"{bone}: folds")
        return inner_cortical_surface(outer, thickness_mm, bone, **kw)

    def remesh_opens(mesh, edge_mm, bone="bone"):
        raise BoneError(f"{bone}: isotropic remeshing opened the surface")

    monkeypatch.setattr(prepare_stage, "inner_cortical_surface", first_try_folds)
    monkeypatch.setattr(prepare_stage, "isotropic_remesh", remesh_opens)
    with caplog.at_level(logging.INFO, logger="bonepipe"):
        outer, inner, _, info = prepare_bone(sphere(5.0), thickness_mm=0.25, bone="ball")
    assert "ball: isotropic remeshing opened the surface; offsetting the given surface instead" in caplog.text
    assert info["remeshed_faces"] is None and len(outer.faces) == len(sphere(5.0).faces)
    assert len(calls) == 3  # the first try, the given surface, the anchor
