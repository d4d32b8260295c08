"""The shape diameter function as defined (bonepipe.mesh.sdf.shape_diameter): analytic shapes,
invariance to where and how a surface sits, the cone, sampling, threads."""

import subprocess
import sys

import numpy as np
import pytest
import trimesh
from conftest import egg_field

from bonepipe.mesh.sdf import cone_directions, shape_diameter
from bonepipe.morphometry.mesh import sdf_length_stats
from bonepipe.stages.iso import extract_isosurface

R = trimesh.transformations.rotation_matrix(1.1, [0.3, -0.5, 0.8])


def rod(diameter=1.0, length=20.0):
    m = trimesh.creation.cylinder(radius=diameter / 2, height=length, sections=96)
    m = trimesh.Trimesh(m.vertices, m.faces).subdivide().subdivide()
    core = np.abs(m.vertices[:, 2]) < length / 4
    return m, core


def slab(thickness=1.0, side=20.0):
    m = trimesh.creation.box(extents=(side, side, thickness))
    for _ in range(4):
        m = m.subdivide()
    core = (np.abs(m.vertices[:, 0]) < side / 4) & (np.abs(m.vertices[:, 1]) < side / 4)
    return m, core


def placed(mesh, shift, rotate):
    m = mesh.copy()
    if rotate:
        m.apply_transform(R)
    m.apply_translation(shift)
    return m


@pytest.mark.parametrize("shift", [(0, 0, 0), (300, 0, 0), (0, -212, 212)])
@pytest.mark.parametrize("rotate", [False, True])
def test_a_rod_reads_its_diameter_and_a_slab_its_thickness_anywhere(shift, rotate):
    m, core = rod(1.0)
    assert np.median(shape_diameter(placed(m, shift, rotate))[core]) == pytest.approx(1.0, rel=0.03)
    m, core = slab(0.6)
    assert np.median(shape_diameter(placed(m, shift, rotate))[core]) == pytest.approx(0.6, rel=0.05)


def test_the_value_moves_with_the_surface():
    m, _ = rod(0.8)
    here = shape_diameter(m)
    assert np.abs(shape_diameter(placed(m, (200, -150, 300), False)) - here).max() < 1e-6
    assert np.abs(shape_diameter(placed(m, (200, -150, 300), True)) - here).max() < 1e-3


def test_the_cone_is_honoured():
    m, core = slab(1.0)
    narrow, wide = (np.median(shape_diameter(m, 30, c)[core]) for c in (40, 150))
    assert narrow < wide  # oblique rays through a slab are longer
    d, angles = cone_directions(30, 40)
    assert np.all(np.degrees(np.arccos(d[:, 2])) <= 20 + 1e-9) and np.allclose(np.linalg.norm(d, axis=1), 1)
    assert np.allclose(np.arccos(d[:, 2]), angles)
    with pytest.raises(ValueError):
        shape_diameter(m, 30, 180)
    with pytest.raises(ValueError):
        shape_diameter(m, 0, 90)


def test_a_sphere_reads_its_diameter_and_threads_change_nothing():
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.75)
    one = shape_diameter(ball, 30, 120)
    assert np.median(one) == pytest.approx(1.5, rel=0.03)
    assert np.array_equal(one, shape_diameter(ball, 30, 120, threads=2))


def test_sampling_keeps_the_mean_on_a_trabecular_surface(egg_bone):
    # thickness varies on the scale of a strut: casting from one face per 0.1 mm cube keeps the
    # area-weighted mean within 1 % (measured 0.7 % on a 35 % T6 trabecular surface)
    _, inner, _, _ = egg_bone
    f = egg_field(inner, n_waves=300)
    solid = extract_isosurface(f["G"], f["origin_mm"], f["spacing_mm"], f["level"])
    full = shape_diameter(solid, 30, 120)
    sampled = shape_diameter(solid, 30, 120, sample_mm=0.1)
    area = np.zeros(len(solid.vertices))
    for k in range(3):
        np.add.at(area, solid.faces[:, k], solid.area_faces / 3)
    mean = lambda s: (s * area).sum() / area.sum()  # noqa: E731
    assert (full > 0).mean() > 0.99
    assert mean(sampled) == pytest.approx(mean(full), rel=0.01)


def test_the_sample_cubes_mean_is_kept_when_sampled():
    # validate's Tb.Th.SDF in sample cubes, cast from one face per 0.25 mm cube (validate.sdf_sample_mm)
    m, _ = rod(1.0)
    cubes = [(np.array([-1.0, -1.0, -3.0]), np.array([1.0, 1.0, 1.0]))]
    every = sdf_length_stats(m, 30, cubes=cubes)
    sampled = sdf_length_stats(m, 30, cubes=cubes, sample_mm=0.25)
    assert every["n_vertices"] == sampled["n_vertices"] > 0
    assert every["mean"] == pytest.approx(1.0, rel=0.03)
    assert sampled["mean"] == pytest.approx(every["mean"], rel=0.01)


def test_only_the_vertices_asked_for_are_measured():
    m, core = rod(1.0)
    some = np.flatnonzero(core)[::5]
    part = shape_diameter(m, vertices=some)
    assert np.all(part[np.setdiff1d(np.arange(len(m.vertices)), some)] == 0)
    assert np.allclose(part[some], shape_diameter(m)[some])


# ---------------------------------------------------------------- the ray scene (Embree's C API)
def test_ray_scene_first_hits_on_a_box_are_exact():
    from bonepipe.mesh.raycast import RayScene

    box = trimesh.creation.box(extents=(2.0, 4.0, 6.0))
    axes = np.vstack([np.eye(3), -np.eye(3)])
    with RayScene(box.vertices, box.faces) as scene:
        distance, face = scene.first_hits(np.zeros((6, 3)), axes)
        assert np.allclose(distance, [1, 2, 3, 1, 2, 3], atol=1e-6)
        # each hit face is on the side the ray points to (its outward normal along the ray)
        assert np.allclose(box.face_normals[face], axes)
        # a ray from outside pointing away misses
        distance, face = scene.first_hits([[0.0, 0.0, 10.0]], [[0.0, 0.0, 1.0]])
        assert np.isinf(distance[0]) and face[0] == -1
    with pytest.raises(ValueError, match="closed"):
        scene.first_hits(np.zeros((1, 3)), axes[:1])


def test_ray_scene_agrees_with_embreex_on_a_trabecular_surface(egg_bone):
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    from bonepipe.mesh.raycast import RayScene

    _, inner, _, _ = egg_bone
    f = egg_field(inner, n_waves=300)
    surface = extract_isosurface(f["G"], f["origin_mm"], f["spacing_mm"], f["level"])
    rng = np.random.default_rng(3)
    start = rng.integers(0, len(surface.faces), 20_000)
    o = (surface.triangles_center[start] - 1e-4 * surface.face_normals[start]).astype(np.float32)
    d = rng.normal(size=(len(o), 3))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    reference = rtcore_scene.EmbreeScene()
    TriangleMesh(reference, surface.vertices.astype(np.float32), surface.faces.astype(np.int32))
    hit = reference.run(o, d, output=1)
    with RayScene(surface.vertices, surface.faces) as scene:
        distance, face = scene.first_hits(o, d)
    same = face == hit["primID"]
    assert same.mean() > 0.999
    both = same & (face >= 0)
    assert both.sum() > 10_000
    # embreex's scene is Embree's robust mode: the same hits, distances equal to float32 round-off
    # (grazing rays: up to 2e-6 mm measured)
    assert np.allclose(distance[both], hit["tfar"][both], rtol=1e-5, atol=1e-5)


def test_cone_wall_lengths_are_the_first_hits_on_far_walls():
    from bonepipe.mesh.raycast import RayScene
    from bonepipe.mesh.sdf import cone_directions

    box = trimesh.creation.box(extents=(2.0, 4.0, 6.0))
    directions, theta = cone_directions(7, 40.0)
    x, y, z = np.eye(3)
    origins = np.zeros((2, 3))
    frames = (np.array([y, x]), np.array([z, y]), np.array([x, -z]))  # cones about +x and -z
    with RayScene(box.vertices, box.faces) as scene:
        length = scene.cone_wall_lengths(origins, frames, directions, -box.face_normals, start=0.5)
        # from 0.5 along the axis to the walls x = 1 and z = -3, along each ray, and the start added
        assert np.allclose(length, 0.5 + np.array([[0.5], [2.5]]) / np.cos(theta)[None, :], atol=1e-5)
        # the same rays against outward normals: no far wall
        assert np.isnan(scene.cone_wall_lengths(origins, frames, directions, box.face_normals)).all()
        # the rays are those first_hits casts one by one
        d = np.vstack([directions @ np.vstack([t, b, n]) for t, b, n in zip(*frames)])
        distance, face = scene.first_hits(np.repeat(origins + 0.5 * frames[2], 7, axis=0), d)
        assert np.array_equal(length.ravel(), distance.astype(np.float64) + 0.5)
        with pytest.raises(ValueError, match="alike"):
            scene.cone_wall_lengths(origins, frames[:2] + (np.zeros((3, 3)),), directions, box.face_normals)


def test_ray_scene_rejects_bad_arrays():
    from bonepipe.mesh.raycast import RayScene

    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        RayScene(np.zeros((4, 2)), np.zeros((1, 3), int))
    with pytest.raises(ValueError, match="outside"):
        RayScene(np.zeros((3, 3)), [[0, 1, 5]])
    box = trimesh.creation.box()
    with RayScene(box.vertices, box.faces) as scene, pytest.raises(ValueError, match="alike"):
        scene.first_hits(np.zeros((2, 3)), np.zeros((3, 3)))


def test_the_trimmed_mean_is_the_array_formulas_bit_for_bit():
    from bonepipe.mesh.sdf import _trimmed_weighted_mean, cone_directions

    def as_arrays(length, weight):  # the definition in numpy, as the kernel replaced it
        out = np.zeros(len(length))
        rows = np.isfinite(length).any(axis=1)
        L = length[rows]
        med = np.nanmedian(L, axis=1, keepdims=True)
        sd = np.nanstd(L, axis=1, keepdims=True)
        keep = np.isfinite(L) & (np.abs(L - med) <= sd * (1 + 1e-9) + 1e-12)
        w = np.where(keep, weight[None, :], 0.0)
        out[rows] = (np.where(keep, L, 0.0) * w).sum(axis=1) / w.sum(axis=1)
        return out

    rng = np.random.default_rng(0)
    for rays in (5, 20, 30, 120):
        weight = 1.0 / cone_directions(rays, 120.0)[1]
        length = rng.gamma(3.0, 0.2, (5_000, rays))
        length[rng.random(length.shape) < 0.3] = np.nan
        length[:10] = np.nan  # rows without a far wall read 0
        out = _trimmed_weighted_mean(length, weight)
        assert np.array_equal(out, as_arrays(length, weight)) and np.all(out[:10] == 0)


def test_a_later_ray_scene_leaves_no_thread_spinning():
    # Embree with TBB: a one-thread device after a process's first kept a worker spinning on a
    # core for as long as its scene lived; in a fresh process, the second scene's idle half
    # second must cost no CPU
    code = (
        "import time, trimesh\n"
        "from bonepipe.mesh.raycast import RayScene\n"
        "m = trimesh.creation.icosphere(4)\n"
        "for k in range(2):\n"
        "    with RayScene(m.vertices, m.faces, threads=1):\n"
        "        c = time.process_time(); time.sleep(0.5); idle = time.process_time() - c\n"
        "print(idle)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert float(out.stdout.split()[-1]) < 0.1


def test_inward_normals_are_numpys_cross_and_norm_bit_for_bit():
    """The compiled pass gives the bits of ``-cross(b - a, c - a) / norm`` (1 where the norm is 0)."""
    from bonepipe.mesh.sdf import _inward_normals

    rng = np.random.default_rng(12)
    v = rng.normal(size=(500, 3)) * [1.0, 30.0, 1e-3] + [0.0, 0.0, 1107.2]
    faces = rng.integers(0, len(v), size=(2000, 3))
    faces[0] = [3, 3, 4]  # a degenerate face: zero normal, zero length
    a, b, c = (v[faces[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    length = np.linalg.norm(normal, axis=1)
    inward, got_length = _inward_normals(v, faces)
    assert np.array_equal(got_length, length) and got_length[0] == 0
    assert np.array_equal(inward, -normal / np.where(length > 0, length, 1.0)[:, None])


def test_face_tangents_are_numpys_norm_and_cross_bit_for_bit():
    from bonepipe.mesh.sdf import _inward_normals, _tangents

    rng = np.random.default_rng(13)
    v = rng.normal(size=(500, 3)) * [1.0, 30.0, 1e-3] + [0.0, 0.0, 1107.2]
    faces = rng.integers(0, len(v), size=(2000, 3))
    faces[0] = [3, 3, 4]  # a zero first edge
    inward, _ = _inward_normals(v, faces)
    tangent = v[faces[:, 1]] - v[faces[:, 0]]
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-300)
    got_tangent, got_bitangent = _tangents(v, faces, inward)
    assert np.array_equal(got_tangent, tangent) and np.array_equal(got_bitangent, np.cross(inward, tangent))
