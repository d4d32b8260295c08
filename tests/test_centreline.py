"""Tests for bonepipe.phantom.centreline: the centreline of a long bone from its closed surface."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import shared_path
from manifold3d import CrossSection, Manifold

from bonepipe.errors import BoneError
from bonepipe.mesh.convert import from_manifold
from bonepipe.phantom import build_bone
from bonepipe.phantom.anatomy import _rib_centerline, _rib_profile
from bonepipe.phantom.centreline import _polyline_distance, _tangents, centreline_residuals, extract_centreline

ARC_R, TUBE_R, ARC_DEG = 60.0, 4.0, 150.0


# ---------------------------------------------------------------- helpers
def capsule(length: float, radius: float) -> Manifold:
    """A cylinder of ``length`` along z, centred, with hemispherical ends."""
    body = Manifold.cylinder(length, radius, radius, 32).translate((0.0, 0.0, -length / 2))
    ends = [Manifold.sphere(radius, 32).translate((0.0, 0.0, z)) for z in (-length / 2, length / 2)]
    return body + ends[0] + ends[1]


def arc_deviation(points: np.ndarray) -> np.ndarray:
    """Distance (mm) of points to the torus segment's axis circle (radius ARC_R in the xy plane)."""
    return np.hypot(np.hypot(points[:, 0], points[:, 1]) - ARC_R, points[:, 2])


def assert_evenly_ordered(c: np.ndarray, step: float) -> None:
    """One ordered path: equal steps of about ``step`` that never turn back."""
    d = np.linalg.norm(np.diff(c, axis=0), axis=1)
    np.testing.assert_allclose(d, d.mean(), rtol=0.01)  # equal in arc length: the chords to 1 % in bends
    assert abs(d.mean() - step) < 0.5 * step
    u = np.diff(c, axis=0) / d[:, None]
    assert np.min(np.sum(u[1:] * u[:-1], axis=1)) > np.cos(np.radians(20.0))


def load_real(name: str) -> trimesh.Trimesh:
    """A BodyParts3D bone (mm), its largest component.

    load_mesh merges the OBJ's vertices per position (``trimesh.load(process=True)``
    keeps the copies that differ in normal, which leaves the surface open).
    """
    from bonepipe.io.mesh import load_mesh
    from bonepipe.mesh.topology import largest_component

    folder = shared_path("data", "meshes", "bodyparts3d")
    (path,) = folder.glob(f"{name}__*.obj")
    return largest_component(load_mesh(path))[0]


@pytest.fixture(scope="module")
def torus_segment() -> trimesh.Trimesh:
    """A tube of radius 4 mm swept along a 60 mm circular arc of 150 degrees in the xy plane, flat ends."""
    from importlib.metadata import version

    disc = CrossSection.circle(TUBE_R, 48).translate((ARC_R, 0.0))
    # rings 1 degree apart: manifold3d 4 counts revolve's segments over a full turn, 3.x over the arc
    segments = 360 if int(version("manifold3d").split(".")[0]) >= 4 else 150
    return from_manifold(Manifold.revolve(disc, segments, ARC_DEG))


@pytest.fixture(scope="module")
def torus_centreline(torus_segment) -> np.ndarray:
    return extract_centreline(torus_segment)


# ---------------------------------------------------------------- exact shapes
def test_torus_segment_centreline_is_the_arc(torus_segment, torus_centreline):
    c = torus_centreline
    assert_evenly_ordered(c, 1.0)
    assert np.max(arc_deviation(c)) < 0.3
    assert np.mean(arc_deviation(c)) < 0.05
    # end to end: the flat end caps at 0 and 150 degrees
    angle = np.sort(np.degrees(np.arctan2(c[[0, -1], 1], c[[0, -1], 0])))
    np.testing.assert_allclose(angle, [0.0, ARC_DEG], atol=0.2)
    r = centreline_residuals(torus_segment, c)
    assert r["length_mm"] == pytest.approx(ARC_R * np.radians(ARC_DEG), rel=1e-3)
    assert r["max_curvature_per_mm"] < 1.5 / ARC_R
    assert np.median(r["curvature_per_mm"]) == pytest.approx(1.0 / ARC_R, rel=0.05)
    assert not r["outside"].any()
    assert r["max_interior_centroid_offset_mm"] < 0.05
    assert np.max(r["overshoot_mm"]) < 0.3  # the last few mm run straight, off the arc by < 0.1 mm
    assert torus_segment.contains(c).all()


def test_residuals_of_the_exact_arc(torus_segment):
    # the ends 0.01 mm inside the flat end caps (a plane through a cap face is degenerate)
    theta = np.linspace(0.01, ARC_R * np.radians(ARC_DEG) - 0.01, 301) / ARC_R
    arc = ARC_R * np.column_stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)])
    r = centreline_residuals(torus_segment, arc)
    assert r["max_centroid_offset_mm"] < 0.01
    # the surface's vertices lie on the tube (its 48-gon's corners), 4 mm from the axis
    np.testing.assert_allclose(r["vertex_distance_mm"], TUBE_R, atol=0.01)
    assert r["vertex_s_mm"].min() >= 0.0 and r["vertex_s_mm"].max() <= r["length_mm"]
    np.testing.assert_allclose(r["section_area_mm2"], np.pi * TUBE_R**2, rtol=0.01)
    np.testing.assert_allclose(r["section_extent_mm"], 2 * TUBE_R, rtol=0.01)
    assert r["max_curvature_per_mm"] == pytest.approx(1.0 / ARC_R, rel=1e-3)
    np.testing.assert_allclose(r["overshoot_mm"], 0.01, atol=1e-3)
    assert r["length_mm"] == pytest.approx(ARC_R * np.radians(ARC_DEG) - 0.02, rel=1e-4)


def test_inward_winding_gives_the_same_curve(torus_segment, torus_centreline):
    inverted = trimesh.Trimesh(torus_segment.vertices, torus_segment.faces[:, ::-1], process=False)
    c = extract_centreline(inverted)
    np.testing.assert_allclose(c, torus_centreline, atol=1e-9)


def test_step_sets_the_spacing(torus_segment):
    c = extract_centreline(torus_segment, step_mm=2.5, smoothing_mm=5.0)
    assert_evenly_ordered(c, 2.5)
    assert np.max(arc_deviation(c)) < 0.3


def test_capsule_axis_end_to_end():
    c = extract_centreline(from_manifold(capsule(60.0, 4.0).rotate((0.0, 30.0, 0.0))))
    # the axis from pole to pole: 60 mm plus the two 4 mm caps
    r = np.linalg.norm(np.cross(c, np.array([np.sin(np.radians(30.0)), 0.0, np.cos(np.radians(30.0))])), axis=1)
    assert np.max(r) < 0.05
    assert np.linalg.norm(c[-1] - c[0]) == pytest.approx(68.0, abs=0.05)


# ---------------------------------------------------------------- procedural ribs
@pytest.mark.parametrize("k", [1, 6, 12])
def test_procedural_rib_matches_its_sweep_axis(k):
    mesh = build_bone(f"rib_L{k}")
    # the rib is swept along C (in the mesh's own frame at scale 1), with end caps c0 and c1 long
    C, s, L, s_tub = _rib_centerline(k)
    _, _, c0, c1 = _rib_profile(k, s, L, s_tub)
    c = extract_centreline(mesh, bone=f"rib_L{k}")
    assert_evenly_ordered(c, 1.0)
    d, _ = _polyline_distance(C, c)
    assert d.mean() < 0.1
    assert d.max() < 1.0
    r = centreline_residuals(mesh, c)
    assert r["length_mm"] == pytest.approx(L + c0 + c1, rel=0.01)
    assert not r["outside"].any()
    # the curve reaches both caps' poles along the axis (a round cap leaves the exit point free across it)
    t = _tangents(C)
    poles, outward = np.array([C[0] - c0 * t[0], C[-1] + c1 * t[-1]]), np.array([-t[0], t[-1]])
    ends = c[[0, -1]] if np.linalg.norm(c[0] - poles[0]) < np.linalg.norm(c[-1] - poles[0]) else c[[-1, 0]]
    assert np.max(np.abs(np.sum((ends - poles) * outward, axis=1))) < 0.5
    assert np.max(np.linalg.norm(ends - poles, axis=1)) < 2.0


# ---------------------------------------------------------------- real bones (BodyParts3D)
# length range (mm), interior section-centroid offset (mm), overshoot past the ends (mm)
REAL = {
    "rib_left_06": ((280.0, 330.0), 1.0, 3.0),
    "rib_left_01": ((95.0, 120.0), 2.0, 3.0),  # short, flat and strongly bent
    "rib_right_12": ((105.0, 135.0), 1.0, 3.0),  # short, its head bent up
    "clavicle_left": ((150.0, 185.0), 1.5, 6.0),  # broad knobbed sternal end, cut obliquely
}


@pytest.mark.parametrize("name", list(REAL))
def test_real_bone_centreline(name):
    (lo, hi), max_offset, max_overshoot = REAL[name]
    mesh = load_real(name)
    c = extract_centreline(mesh, bone=name)
    assert_evenly_ordered(c, 1.0)
    assert mesh.contains(c).all()
    r = centreline_residuals(mesh, c)
    assert lo < r["length_mm"] < hi
    assert not r["outside"].any()
    # outside the end zones (half a section diameter from each end) the curve runs through the centroids
    assert np.mean(r["end_zone"]) < 0.2
    assert r["max_interior_centroid_offset_mm"] < max_offset
    assert np.median(r["centroid_offset_mm"]) < 0.5
    assert np.max(r["overshoot_mm"]) < max_overshoot
    assert r["max_curvature_per_mm"] < 0.2
    # every surface point is within the bone's width of the curve
    assert np.max(r["vertex_distance_mm"]) < np.nanmax(r["section_extent_mm"])


def test_moved_bone_gives_the_moved_curve():
    # the voxel grid lies differently on a mirrored, turned and shifted copy: the curve must not depend on it
    left = build_bone("rib_L12")
    right = build_bone("rib_R12")  # its mirror image in x = 0
    move = trimesh.transformations.rotation_matrix(0.4, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0])
    move[:3, 3] = [10.3, -7.7, 0.45]
    c_left = extract_centreline(left)
    c_right = extract_centreline(right.copy().apply_transform(move))
    back = trimesh.transform_points(c_right, np.linalg.inv(move)) * np.array([-1.0, 1.0, 1.0])
    d, _ = _polyline_distance(back, c_left)
    assert d.mean() < 0.05
    assert d.max() < 0.5  # at the ends


@pytest.mark.slow
def test_every_real_rib_and_clavicle():
    folder = shared_path("data", "meshes", "bodyparts3d")
    names = sorted(p.name.split("__")[0] for p in folder.glob("*.obj") if p.name.startswith(("rib_", "clavicle_")))
    assert len(names) == 26
    for name in names:
        mesh = load_real(name)
        c = extract_centreline(mesh, bone=name)
        r = centreline_residuals(mesh, c)
        assert 90.0 < r["length_mm"] < 330.0, name
        assert not r["outside"].any(), name
        assert np.median(r["centroid_offset_mm"]) < 0.5, name
        assert r["max_interior_centroid_offset_mm"] < 2.0, name
        assert r["max_curvature_per_mm"] < 0.2, name
        assert np.max(r["overshoot_mm"]) < 6.0, name


# ---------------------------------------------------------------- bad input
def test_rejects_an_open_surface(torus_segment):
    holed = trimesh.Trimesh(torus_segment.vertices, torus_segment.faces[1:], process=False)
    with pytest.raises(BoneError, match="holed: the surface is not closed"):
        extract_centreline(holed, bone="holed")


def test_rejects_two_bodies():
    two = from_manifold(capsule(60.0, 4.0) + capsule(60.0, 4.0).translate((30.0, 0.0, 0.0)))
    with pytest.raises(BoneError, match="2 components"):
        extract_centreline(two)


@pytest.mark.parametrize(
    "shape",
    [Manifold.sphere(10.0, 64), Manifold.cube((20.0, 20.0, 20.0), True), capsule(12.0, 4.0)],
    ids=["sphere", "cube", "stubby capsule"],
)
def test_rejects_a_bone_that_is_not_elongated(shape):
    with pytest.raises(BoneError, match="not an elongated bone"):
        extract_centreline(from_manifold(shape))


@pytest.mark.parametrize("angles", [(0.0, 120.0, 240.0), (0.0, 90.0, 180.0)], ids=["Y", "T"])
def test_rejects_a_branched_bone(angles):
    arm = capsule(60.0, 4.0).translate((0.0, 0.0, 30.0))
    branched = arm.rotate((angles[0], 0.0, 0.0)) + arm.rotate((angles[1], 0.0, 0.0)) + arm.rotate((angles[2], 0.0, 0.0))
    with pytest.raises(BoneError, match="not a single path: a side branch"):
        extract_centreline(from_manifold(branched))


def test_rejects_a_bone_thinner_than_the_voxels():
    with pytest.raises(BoneError, match="finer spacing_mm"):
        extract_centreline(from_manifold(capsule(60.0, 0.3)), spacing_mm=1.0)


@pytest.mark.parametrize(
    "kw", [{"spacing_mm": 0.0}, {"step_mm": -1.0}, {"smoothing_mm": float("nan")}, {"spacing_mm": True}]
)
def test_rejects_bad_parameters(torus_segment, kw):
    with pytest.raises(BoneError, match=f"{next(iter(kw))} must be a positive number"):
        extract_centreline(torus_segment, **kw)


def test_residuals_reject_a_bad_curve(torus_segment):
    with pytest.raises(ValueError, match=r"\(M, 3\) array"):
        centreline_residuals(torus_segment, np.zeros((2, 3)))


def test_the_stage_gives_a_frame_that_does_not_fold_over_the_first_rib():
    from pathlib import Path

    from bonepipe.frame import CentrelineFrame
    from bonepipe.io.mesh import load_mesh
    from bonepipe.stages.centreline import bone_centreline

    # the sharpest bend of the real ribs (shipped with the package: no ../shared needed)
    data = Path(__file__).resolve().parents[1] / "src" / "bonepipe" / "phantom" / "bodyparts3d"
    rib = load_mesh(next(data.glob("rib_left_01__*")))
    points, info = bone_centreline(rib, margin_mm=0.7, bone="rib_L1")
    assert info["max_bend"] < 0.8 and info["tries"][-1]["smoothing_mm"] == info["smoothing_mm"]
    frame = CentrelineFrame(points)
    _, J = frame.local(rib.vertices, jacobian=True)
    det = np.linalg.det(J)
    assert 0.95 <= det.min() and det.max() <= 1.05  # the bound, over the whole surface
    with pytest.raises(ValueError, match="max_bend"):
        bone_centreline(rib, margin_mm=0.7, bone="rib_L1", max_bend=1.0)
    with pytest.raises(ValueError, match="margin_mm"):
        bone_centreline(rib, margin_mm=-1.0, bone="rib_L1")


def test_the_frame_holds_on_the_faces_of_a_coarse_real_mesh_not_only_at_its_vertices():
    from pathlib import Path

    import trimesh

    from bonepipe.frame import CentrelineFrame
    from bonepipe.io.mesh import load_mesh
    from bonepipe.stages.centreline import bone_centreline

    # the real clavicle has 30 mm edges: tested at its vertices only, its frame folded at 0.96 on
    # field grid points half a millimetre off its faces
    data = Path(__file__).resolve().parents[1] / "src" / "bonepipe" / "phantom" / "bodyparts3d"
    clavicle = load_mesh(next(data.glob("clavicle_left__*")))
    points, info = bone_centreline(clavicle, margin_mm=0.7, bone="clavicle_L")
    samples, faces = trimesh.sample.sample_surface_even(clavicle, 30_000, seed=1)
    around = np.vstack([samples + t * clavicle.face_normals[faces] for t in (-2.0, 0.0, 0.6)])
    assert CentrelineFrame(points).bend(around).max() < 0.85


def test_the_stage_takes_finer_voxels_for_a_thin_bone():
    from bonepipe.stages.centreline import bone_centreline

    # a 0.8 mm thick bent rod: at 1 mm voxels the solid holds next to no voxel
    rod = from_manifold(Manifold.cylinder(40.0, 0.4, 0.4, 24).warp(lambda v: [v[0] + 0.004 * v[2] ** 2, v[1], v[2]]))
    points, info = bone_centreline(rod, margin_mm=0.1, bone="thin rod")
    assert info["skeleton_voxel_mm"] < 1.0
    assert abs(info["length_mm"] - 40.0) < 4.0 and len(points) > 10
