"""Band Booleans (bonepipe.mesh.boolean) against the whole-surface Booleans they replace."""

import tempfile

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold

from bonepipe.mesh import boolean
from bonepipe.mesh.contour import contour_surface
from bonepipe.mesh.convert import from_manifold, to_manifold
from bonepipe.mesh.topology import is_closed_oriented


def gyroid_solid(clip_radius=None, half=5.6, h=0.1):
    """Closed marching-cubes surface of a gyroid-like network, cut by a ball or a box."""
    x = np.arange(-6, 6 + h / 2, h)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    G = np.sin(3 * X) * np.cos(3 * Y) + np.sin(3 * Y) * np.cos(3 * Z) + np.sin(3 * Z) * np.cos(3 * X)
    if clip_radius is not None:
        G = np.minimum(G, clip_radius - np.sqrt(X**2 + Y**2 + Z**2))
    else:
        G = np.minimum.reduce([G, half - np.abs(X), half - np.abs(Y), half - np.abs(Z)])
    mesh, closed = contour_surface(np.asfortranarray(G, dtype=np.float32), np.full(3, -6.0), h, 0.0)
    assert closed
    return mesh


CUBE_TOP = [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]  # counter-clockwise seen from above


@pytest.fixture(scope="module")
def ball():
    return trimesh.creation.icosphere(4, radius=4.0)


def test_band_booleans_equal_whole_booleans(ball):
    # like the thinned trabecular solid: cut just outside the surface it is intersected with
    big = gyroid_solid(clip_radius=4.15)
    calls = []
    band, info = boolean.banded_booleans(
        big, ball, min_faces=0, progress=lambda done, total: calls.append((done, total))
    )
    whole = boolean.whole_booleans(big, ball)
    assert info["path"] == "band" and 0 < info["band_face_fraction"] < 0.7
    assert calls == [(k, 7) for k in range(1, 8)]  # the band's steps, in order, each once (no widening here)
    for op in boolean.OPS:
        mesh, on_small = band[op]
        ref, ref_on_small = whole[op]
        # what must hold, not the triangulation (manifold3d 4 triangulates the band's cut differently)
        assert is_closed_oriented(mesh)
        assert mesh.volume == pytest.approx(ref.volume, rel=1e-6)
        assert mesh.area == pytest.approx(ref.area, rel=1e-6)
        assert mesh.area_faces[on_small].sum() == pytest.approx(ref.area_faces[ref_on_small].sum(), rel=1e-6)
        assert mesh.euler_number == ref.euler_number
        assert len(mesh.split(only_watertight=False)) == len(ref.split(only_watertight=False))
    # the two results partition the ball
    total = band["intersection"][0].volume + band["small_minus_big"][0].volume
    assert total == pytest.approx(ball.volume, rel=1e-6)
    # a caller that gives the big surface up gets the same results, bit for bit, and it empty
    # (moved 3 mm: about a frame offset, so the Booleans work on a copy)
    given = trimesh.Trimesh(big.vertices + 3.0, big.faces.copy(), process=False)
    ball3 = trimesh.Trimesh(ball.vertices + 3.0, ball.faces, process=False)
    moved, _ = boolean.banded_booleans(trimesh.Trimesh(given.vertices, given.faces, process=False), ball3, min_faces=0)
    released, _ = boolean.banded_booleans(given, ball3, min_faces=0, release_big=True)
    assert len(given.faces) == 0 and len(given.vertices) == 0
    for op in boolean.OPS:
        assert np.array_equal(released[op][0].vertices, moved[op][0].vertices)
        assert np.array_equal(released[op][0].faces, moved[op][0].faces)


def test_to_manifold_keep_vertices_keeps_a_vertex_of_coplanar_faces():
    # a unit cube whose top face is four triangles about its centre: manifold3d merges them into
    # one face and a Boolean drops the centre as redundant, though the cut is 0.4 mm away
    box = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]])
    top = np.isclose(box.triangles_center[:, 2], 1)
    corners = [int(np.flatnonzero(np.all(np.isclose(box.vertices, p), axis=1))[0]) for p in CUBE_TOP]
    centre = len(box.vertices)
    fan = [[a, b, centre] for a, b in zip(corners, corners[1:] + corners[:1])]
    cube = trimesh.Trimesh(
        np.vstack([box.vertices, [[0.5, 0.5, 1.0]]]), np.vstack([box.faces[~top], fan]), process=False
    )
    assert is_closed_oriented(cube)
    cut = Manifold.cube((0.7, 2, 2)).translate((-0.1, -0.5, -0.5))

    def keeps_centre(solid):
        points = np.asarray((solid ^ cut).to_mesh().vert_properties)[:, :3]
        return bool(np.all(points == [0.5, 0.5, 1.0], axis=1).any())

    assert not keeps_centre(to_manifold(cube))
    assert keeps_centre(to_manifold(cube, keep_vertices=True))


def test_band_on_flat_walls_needs_no_widening(caplog):
    # a box-clipped network has exactly coplanar marching-cubes faces on its walls, where the
    # band's loops cross them: no loop vertex may be collapsed by the Booleans (the join would
    # open and the band be widened and computed again)
    big = gyroid_solid(half=3.0)
    small = trimesh.creation.icosphere(4, radius=3.2)
    calls = []
    with caplog.at_level("INFO", logger="bonepipe"):
        band, info = boolean.banded_booleans(big, small, min_faces=0, progress=lambda done, total: calls.append(done))
    assert info["path"] == "band" and calls == list(range(1, 8))
    assert "widened" not in caplog.text
    whole = boolean.whole_booleans(big, small)
    for op in boolean.OPS:
        assert is_closed_oriented(band[op][0])
        assert band[op][0].volume == pytest.approx(whole[op][0].volume, rel=1e-6)


def test_surface_store_sets_its_arrays_aside_and_reads_them_back(ball, tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    moved = trimesh.Trimesh(ball.vertices + 0.1, ball.faces, process=False)  # not float32-exact
    store = boolean._SurfaceStore(moved)
    assert store["faces"].dtype == np.int32 and store["vertices"].dtype == np.float32
    store.spill()
    assert len(list(tmp_path.iterdir())) == 1
    assert np.array_equal(store["faces"], ball.faces)
    # the whole-surface path gets the float64 vertices as given
    assert np.array_equal(store.mesh().vertices, moved.vertices)
    store.spill()  # set aside again: the file is still there
    assert np.array_equal(store["vertices"], moved.vertices.astype(np.float32))
    assert len(list(tmp_path.iterdir())) == 1
    del store  # the directory goes with the store
    assert list(tmp_path.iterdir()) == []


def test_band_widened_after_the_surface_was_set_aside_leaves_no_files(ball, tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    big = gyroid_solid(clip_radius=4.15)
    whole = boolean.whole_booleans(big, ball)
    calls = []
    real = boolean._boundary_mismatch

    def fail_first_check(*args):
        # the first try's band "re-triangulated as built" at a loop: widened after the spill
        calls.append(1)
        return np.array([0]) if len(calls) == 1 else real(*args)

    monkeypatch.setattr(boolean, "_boundary_mismatch", fail_first_check)
    caplog.set_level("INFO", logger="bonepipe")
    band, info = boolean.banded_booleans(big, ball, min_faces=0)
    assert info["path"] == "band" and "band widened" in caplog.text
    for op in boolean.OPS:
        mesh = band[op][0]
        assert is_closed_oriented(mesh)
        assert mesh.volume == pytest.approx(whole[op][0].volume, rel=1e-6)
    del band
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_band_falls_back_to_whole_surface_when_a_cap_would_be_cut(ball, caplog):
    # a network that runs out of the ball in every direction: its far outside piece has long
    # loops whose caps cross the ball; the result must still be the exact Boolean
    big = gyroid_solid()
    with caplog.at_level("INFO", logger="bonepipe"):
        band, info = boolean.banded_booleans(big, ball, ("intersection",), min_faces=0)
    whole = boolean.whole_booleans(big, ball, ("intersection",))
    assert info["path"] in ("band", "whole")
    mesh = band["intersection"][0]
    assert is_closed_oriented(mesh)
    assert mesh.volume == pytest.approx(whole["intersection"][0].volume, rel=1e-6)
    if info["path"] == "whole":
        assert "computing it on the whole surface" in caplog.text


def test_surface_distance_is_exact(ball):
    d = boolean.SurfaceDistance(ball, resolution_mm=0.2)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-6, 6, (2000, 3))
    # the icosphere lies within 0.01 mm inside r = 4 (its vertices on it)
    true = np.abs(np.linalg.norm(pts, axis=1) - 4.0)
    far = d.farther_than(pts, 0.5)
    assert not np.any(far & (true < 0.49))
    assert np.all(far[true > 0.51])
    # per-point reaches, and the points the KD-tree's bound cannot settle (within 0.2 mm of the reach)
    reach = rng.uniform(0.1, 1.0, len(pts))
    far = d.farther_than(pts, reach)
    assert not np.any(far & (true < reach - 0.01))
    assert np.all(far[true > reach + 0.01])


def test_surface_distance_decides_as_the_exact_distance_everywhere(ball):
    """Settled by the lattice's bounds (well within or beyond the reach) or by the exact distance,
    every point is decided as libigl's exact point-triangle distance decides it."""
    import igl

    d = boolean.SurfaceDistance(ball, resolution_mm=0.2)
    rng = np.random.default_rng(3)
    direction = rng.normal(size=(20000, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    pts = direction * rng.uniform(3.0, 5.0, (len(direction), 1))  # 0-1 mm from the sphere
    sq, _, _ = igl.point_mesh_squared_distance(pts, np.asarray(ball.vertices, np.float64), np.asarray(ball.faces))
    for reach in (0.3, rng.uniform(0.05, 0.9, len(pts))):
        far = d.farther_than(pts, reach)
        assert np.array_equal(far, sq > np.broadcast_to(reach, len(pts)) ** 2)
        assert 0 < far.mean() < 1


def test_unknown_boolean_is_a_clear_error(ball):
    with pytest.raises(ValueError, match="unknown Boolean"):
        boolean.banded_booleans(ball, ball, ("union",))


def test_cap_loops_from_the_cache_are_the_fresh_caps(ball):
    # the loops between a sphere's band (z > 1) and its far faces, capped fresh and from a
    # cache; a second band (z > 0.5 too) shares no loop and fills every loop anew
    v, f = np.asarray(ball.vertices), np.asarray(ball.faces)

    def caps_of(near, cache):
        band, loop, label = boolean.split_band(f, near)
        return boolean.cap_loops(v, loop, label, f[band], cache=cache)

    near = v[:, 2] > 1.0
    fresh = caps_of(near, None)
    cache = {}
    assert np.array_equal(caps_of(near, cache), fresh)
    n_cached = len(cache)
    assert n_cached >= 1
    assert np.array_equal(caps_of(near, cache), fresh) and len(cache) == n_cached  # all hits
    wider = v[:, 2] > 0.5
    assert np.array_equal(caps_of(wider, cache), caps_of(wider, None))
    assert len(cache) > n_cached


def test_winding_numbers_of_many_points_at_once():
    ball = from_manifold(Manifold.sphere(2.0, 48))
    pts = np.array([[0.0, 0.0, 0.0], [0.3, -1.2, 0.5], [3.0, 0.0, 0.0], [0.0, 2.5, -2.5]])
    v, f = np.asarray(ball.vertices), np.asarray(ball.faces)
    assert boolean.winding_numbers(pts, v, f).tolist() == [1, 1, 0, 0]
    assert boolean.winding_numbers(pts, v, f[:, ::-1]).tolist() == [-1, -1, 0, 0]
    assert boolean.winding_numbers(pts[1], v, f).tolist() == [1]  # one point, as a 3-vector


def test_longest_edge_and_needles_are_those_of_the_edge_vectors():
    from bonepipe.mesh.measure import kernel_faces

    rng = np.random.default_rng(0)
    verts = rng.random((2000, 3)).astype(np.float32)
    faces = rng.integers(0, 2000, (5000, 3))
    faces[:20, 2] = faces[:20, 1]  # degenerate: two corners the same vertex
    verts[5] = verts[6]
    faces[30] = [5, 6, 7]  # two corners at the same place
    verts[8] = 0.5 * (verts[9] + verts[10])
    faces[40] = [8, 9, 10]  # a corner on the opposite edge: height 0 up to float32 round-off
    a, b, c = (verts[faces[:, k]].astype(np.float64) for k in range(3))
    e0, e1, e2 = b - a, c - b, a - c
    longest_sq = np.maximum.reduce([np.sum(e * e, axis=1) for e in (e0, e1, e2)])
    cross = np.cross(e0, e1)
    expected = np.zeros(len(verts), bool)
    expected[faces[np.sum(cross * cross, axis=1) <= 1e-12 * longest_sq].ravel()] = True
    needle = np.zeros(len(verts), bool)
    longest = boolean._longest_edge_and_needles(verts, kernel_faces(faces), needle)
    assert longest == pytest.approx(np.sqrt(longest_sq.max()), rel=1e-12)
    assert np.array_equal(needle, expected) and needle[[5, 6, 7, 8, 9, 10]].all()


def test_surface_lattice_points_come_within_the_spacing_of_every_point_of_the_surface():
    from scipy.spatial import cKDTree

    # long, thin and large triangles beside small ones, as a real bone surface has
    mesh = trimesh.creation.cylinder(radius=3.0, height=40.0, sections=24)
    mesh = trimesh.util.concatenate([mesh, trimesh.creation.icosphere(3, radius=0.5)])
    spacing = 0.15
    points = boolean.surface_lattice_points(mesh.vertices, mesh.faces, spacing)
    samples, _ = trimesh.sample.sample_surface(mesh, 50_000, seed=7)
    assert cKDTree(points).query(samples)[0].max() <= spacing
    assert cKDTree(points).query(mesh.vertices)[0].max() == 0.0  # the corners are among them
    with pytest.raises(ValueError, match="positive"):
        boolean.surface_lattice_points(mesh.vertices, mesh.faces, 0.0)


def test_far_edges_of_the_band_are_the_band_edges_between_far_vertices(ball):
    from bonepipe.mesh.topology import directed_edges

    faces = np.asarray(ball.faces, np.int64)
    rng = np.random.default_rng(11)
    near = rng.random(len(ball.vertices)) < 0.2
    band = near[faces].any(axis=1)
    edges = directed_edges(faces[band])
    expected = edges[~near[edges].any(axis=1)]
    got = boolean._far_edges_of_band(faces, band, near)
    assert got.dtype == np.int64 and len(got) > 0
    assert sorted(map(tuple, got)) == sorted(map(tuple, expected))
