"""Stage repair (bonepipe.stages.repair), the procedure (bonepipe.mesh.repair) and hole filling
(bonepipe.mesh.holes)."""

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold

from bonepipe.mesh import repair
from bonepipe.mesh.convert import from_manifold
from bonepipe.mesh.holes import fill_loop, fill_loops, loops_from_half_edges
from bonepipe.mesh.topology import is_closed_oriented
from bonepipe.stages.repair import repair_surface


def sphere(r, n=96):
    return from_manifold(Manifold.sphere(r, n))


# ---------------------------------------------------------------- stage
def test_repair_closes_holes_and_reports_topology():
    rod = from_manifold(Manifold.cylinder(2, 3, 3, 64).refine_to_length(0.3))
    holed = trimesh.Trimesh(rod.vertices, np.delete(rod.faces, [5, 6, 40, 41, 900], axis=0), process=False)
    assert not holed.is_watertight
    fixed, _, report = repair_surface(holed, None, bone="rod")
    assert report["repaired"]
    assert fixed.is_watertight and fixed.volume > 0
    assert repair.is_clean(repair.check_mesh(fixed))
    assert report["genus"] == 0 and report["euler_characteristic"] == 2
    assert fixed.volume == pytest.approx(rod.volume, rel=0.02)


def test_repair_leaves_clean_mesh_alone():
    m = sphere(3.0)
    out, _, report = repair_surface(m, np.zeros(len(m.vertices), bool), bone="ball")
    assert not report["repaired"] and out is m


# ---------------------------------------------------------------- procedure
def test_repair_keeps_closed_manifold_when_only_round_off_remains(monkeypatch):
    m = sphere(3.0)
    calls = {"n": 0}
    real_check = repair.check_mesh

    def fake_check(mesh, return_faces=False, candidates=None):
        calls["n"] += 1
        r = real_check(mesh)
        if calls["n"] == 1:  # the input: closed, manifold, 2 faces flagged
            r["self_intersecting_faces"] = 2
        else:  # the attempted repair leaves a hole
            r["boundary_edges"] = 3
        return (r, np.array([0, 1])) if return_faces else r

    monkeypatch.setattr(repair, "check_mesh", fake_check)
    monkeypatch.setattr(repair, "repair_locally", lambda *a, **k: None)  # the local patch fails too
    out, _, report = repair.repair_mesh(m, None, "ball")
    assert out is m and report["residual_self_intersecting_faces"] == 2
    assert out.is_watertight


def test_repair_patches_a_local_defect_locally():
    m = trimesh.creation.icosphere(subdivisions=4, radius=3.0)
    v = m.vertices.copy()
    # push one vertex through the ball and out of the far side: its fan pierces the surface there
    v[0] *= -1.1
    folded = trimesh.Trimesh(v, m.faces, process=False)
    before = repair.check_mesh(folded)
    assert before["self_intersecting_faces"] > 0 and before["boundary_edges"] == 0
    flags = np.zeros(len(v), bool)
    flags[-5:] = True
    # every face tested (the flags lie far from the fold)
    out, out_flags, report = repair.repair_mesh(folded, flags, "ball", max_round_off_fraction=0.05, cut_radius_mm=None)
    assert report["method"].startswith("local")
    assert repair.is_clean(repair.check_mesh(out)) and out.is_watertight
    assert report["genus"] == 0 and abs(out.volume - m.volume) < 0.02 * m.volume
    assert out_flags.sum() == 5  # flags far from the fold survive
    # only the faces near flagged (cut) vertices tested: flags at the fold find it too
    near_fold = np.linalg.norm(v - v[0], axis=1) < 1.0
    out2, _, report2 = repair.repair_mesh(folded, near_fold, "ball", max_round_off_fraction=0.05)
    assert "of the cut" in report2["before"]["self_intersection_test"]
    assert report2["before"]["self_intersecting_faces"] > 0 and report2["method"].startswith("local")
    assert repair.is_clean(repair.check_mesh(out2)) and out2.is_watertight
    # however many faces are flagged (here over the round-off fraction): the local repair first
    out3, _, report3 = repair.repair_mesh(folded, flags, "ball", cut_radius_mm=None)
    assert report3["before"]["self_intersecting_faces"] > 1e-3 * len(folded.faces)
    assert report3["method"].startswith("local") and repair.is_clean(repair.check_mesh(out3))


def test_local_repair_refills_holes_without_new_vertices():
    m = sphere(3.0)
    bad = np.array([0, 10, 11, 500])
    out, _ = repair.repair_locally(m, None, bad)
    assert is_closed_oriented(out) and len(out.vertices) <= len(m.vertices)
    assert repair.is_clean(repair.check_mesh(out))
    assert out.volume == pytest.approx(m.volume, rel=0.01)
    # every vertex of the result is a vertex of the input (holes are filled from their rims)
    assert len(np.unique(np.vstack([m.vertices, out.vertices]), axis=0)) == len(m.vertices)


def test_local_repair_fills_its_holes_together_as_one_at_a_time(monkeypatch):
    # several defects apart: a spike through the ball and vertices jittered by 1.5 edge lengths
    m = trimesh.creation.icosphere(subdivisions=4, radius=3.0)
    rng = np.random.default_rng(2)
    v = m.vertices.copy()
    pick = rng.choice(len(v), 12, replace=False)
    v[pick] += 1.5 * m.edges_unique_length.mean() * rng.normal(size=(12, 3))
    v[0] *= -1.1
    folded = trimesh.Trimesh(v, m.faces, process=False)
    bad = repair.self_intersecting_faces(folded)
    calls = []

    def one_at_a_time(polygons):
        calls.append(len(polygons))
        return [fill_loop(points, chords) for points, chords in polygons]

    out, _ = repair.repair_locally(folded, None, bad)
    monkeypatch.setattr(repair, "fill_loops", one_at_a_time)
    ref, _ = repair.repair_locally(folded, None, bad)
    assert calls[0] > 2  # the holes went to one call
    assert np.array_equal(out.faces, ref.faces) and np.array_equal(out.vertices, ref.vertices)
    assert is_closed_oriented(out) and repair.is_clean(repair.check_mesh(out))


# ---------------------------------------------------------------- holes
def test_fill_loop_least_area_triangulation_of_a_regular_polygon():
    n, r = 12, 2.0
    t = 2 * np.pi * np.arange(n) / n
    p = np.column_stack([r * np.cos(t), r * np.sin(t), np.zeros(n)])
    tri = fill_loop(p)
    assert tri.shape == (n - 2, 3)
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    normal_z = np.cross(b - a, c - a)[:, 2]
    assert np.all(normal_z > 0)  # the polygon's (counter-clockwise) order is kept
    assert 0.5 * normal_z.sum() == pytest.approx(0.5 * n * r**2 * np.sin(2 * np.pi / n), rel=1e-12)
    # a forbidden chord is never used; forbidding all of a vertex's chords still leaves a fan elsewhere
    forbidden = np.zeros((n, n), bool)
    forbidden[0, 2 : n - 1] = forbidden[2 : n - 1, 0] = True
    tri2 = fill_loop(p, forbidden)
    edges = {tuple(sorted(e)) for t3 in tri2 for e in ((t3[0], t3[1]), (t3[1], t3[2]), (t3[0], t3[2]))}
    assert not any((0, k) in edges for k in range(2, n - 1))
    # a non-planar loop (a saddle) is still filled with n - 2 triangles
    p[:, 2] = 0.5 * np.cos(2 * t)
    assert fill_loop(p).shape == (n - 2, 3)
    with pytest.raises(ValueError):
        fill_loop(p[:2])


def test_fill_loops_gives_each_polygon_what_fill_loop_gives_it():
    rng = np.random.default_rng(3)
    polygons = []
    for n in (3, 5, 5, 8, 8, 8, 20, 70):  # groups of one size, a lone one, one split first
        t = 2 * np.pi * np.arange(n) / n
        p = np.column_stack([np.cos(t), 0.7 * np.sin(t), 0.2 * rng.normal(size=n)])
        polygons.append((p, rng.integers(0, n, size=(n // 3, 2)) if n > 3 else None))
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    polygons.append((square, np.array([[0, 2], [1, 3]])))  # both diagonals forbidden: no fill
    many = fill_loops(polygons, batch_entries=1000)  # several batches per size
    for (p, forbidden), tri in zip(polygons, many):
        one = fill_loop(p, forbidden)
        assert (one is None and tri is None) or np.array_equal(one, tri)
    assert many[-1] is None and many[0].shape == (1, 3)


def test_fill_loop_splits_a_long_polygon_and_keeps_its_orientation():
    n = 700
    t = 2 * np.pi * np.arange(n) / n
    p = np.column_stack([np.cos(t), 0.6 * np.sin(t), 0.05 * np.sin(3 * t)])
    tri = fill_loop(p)
    assert tri.shape == (n - 2, 3)
    # every polygon edge once and every chord twice (in opposite directions): a disc
    he = np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    keys = set(map(tuple, he))
    assert len(keys) == len(he)
    boundary = [e for e in keys if (e[1], e[0]) not in keys]
    assert sorted(boundary) == sorted((i, (i + 1) % n) for i in range(n))


def test_loops_from_half_edges_traces_each_cycle_in_its_direction():
    # a square 0-1-2-3 and a triangle 7-5-6, half-edges shuffled
    edges = np.array([[2, 3], [7, 5], [0, 1], [6, 7], [3, 0], [1, 2], [5, 6]])
    loops = loops_from_half_edges(edges)
    assert sorted(len(loop) for loop in loops) == [3, 4]
    for loop in loops:
        walked = {(int(a), int(b)) for a, b in zip(loop, np.roll(loop, -1))}
        assert walked <= set(map(tuple, edges.tolist()))
