"""The shared mesh algorithms: bonepipe.mesh.measure, topology, convert, intersect and offset."""

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold

from bonepipe.errors import BoneError
from bonepipe.mesh.convert import from_manifold, from_meshset, to_manifold, to_meshset, to_polydata
from bonepipe.mesh.intersect import self_intersecting_faces
from bonepipe.mesh.measure import (
    _longest_edge_sq_py,
    component_volumes_areas,
    face_volumes_areas,
    is_float32_exact,
    longest_edge,
    mesh_area,
    mesh_volume,
    vertex_angle_defects,
)
from bonepipe.mesh.offset import inner_cortical_surface, orient_outward
from bonepipe.mesh.topology import (
    drop_slivers,
    face_components,
    is_closed_oriented,
    keep_faces,
    keep_faces_in_place,
    largest_component,
    surface_stats,
    unique_edges,
)


def sphere(r, n=96):
    return from_manifold(Manifold.sphere(r, n))


# ---------------------------------------------------------------- measure
def test_unique_edges_volume_area_match_trimesh():
    m = sphere(1.5, 40)
    e = unique_edges(m.faces, len(m.vertices))
    assert np.array_equal(e, np.unique(np.sort(m.edges_unique, axis=1), axis=0))
    assert mesh_volume(m) == pytest.approx(m.volume, rel=1e-12)
    assert mesh_area(m) == pytest.approx(m.area, rel=1e-12)


def test_measures_in_blocks_equal_one_block():

    m = sphere(1.5, 40)
    vol, area = face_volumes_areas(m)
    vol7, area7 = face_volumes_areas(m, chunk=7)
    assert np.allclose(vol, vol7, rtol=0, atol=1e-15) and np.allclose(area, area7, rtol=0, atol=1e-15)
    assert longest_edge(m) == pytest.approx(np.max(m.edges_unique_length), rel=1e-12)
    assert longest_edge(m) == np.sqrt(_longest_edge_sq_py(m.vertices, m.faces))  # the compiled kernel
    assert is_float32_exact(m.vertices)  # manifold3d computes in float32
    assert not is_float32_exact(m.vertices + 1e-9, block=10)


# ---------------------------------------------------------------- topology
def test_face_components_equal_one_graph_search():
    import scipy.sparse
    import scipy.sparse.csgraph

    rng = np.random.default_rng(3)
    # random faces: long chains of joins in the forest, numbered as scipy's search numbers them
    for n_vertices, n_faces in ((1000, 300), (100_000, 40_000), (50, 2_000)):
        faces = rng.integers(0, n_vertices, (n_faces, 3))
        rows = np.concatenate([faces[:, 0], faces[:, 1]])
        cols = np.concatenate([faces[:, 1], faces[:, 2]])
        graph = scipy.sparse.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n_vertices, n_vertices))
        _, vertex_labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
        _, expected = np.unique(vertex_labels[faces[:, 0]], return_inverse=True)
        assert np.array_equal(face_components(faces, n_vertices), expected)
        assert np.array_equal(face_components(faces.astype(np.int32), n_vertices), expected)
    # two spheres, faces interleaved
    a, b = sphere(1.0, 24), sphere(1.0, 24)
    faces = np.vstack([a.faces, b.faces + len(a.vertices)])[rng.permutation(len(a.faces) * 2)]
    labels = face_components(faces, 2 * len(a.vertices))
    assert np.array_equal(labels, (faces[:, 0] >= len(a.vertices)).astype(int))


def test_closed_oriented_and_components_of_two_balls():
    big, small = sphere(2.0, 48), sphere(0.5, 24)
    small.apply_translation([5.0, 0.0, 0.0])
    tiny = sphere(0.01, 8)
    tiny.apply_translation([0.0, 5.0, 0.0])
    both = trimesh.util.concatenate([big, small, tiny])
    assert is_closed_oriented(both)
    flipped = both.copy()
    flipped.faces[0] = flipped.faces[0, ::-1]
    assert not is_closed_oriented(flipped)
    assert not is_closed_oriented(trimesh.Trimesh(big.vertices, big.faces[1:], process=False))
    # two tetrahedra sharing one edge: every edge used once each way, but that one by four faces
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1]], float)
    tet = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    other = np.where(tet == 2, 4, np.where(tet == 3, 5, tet))[:, ::-1]
    pair = trimesh.Trimesh(v, np.vstack([tet, other]), process=False)
    assert is_closed_oriented(trimesh.Trimesh(v, tet, process=False))
    assert not is_closed_oriented(pair)
    assert surface_stats(trimesh.Trimesh(v, tet, process=False), closed=True) == surface_stats(
        trimesh.Trimesh(v, tet, process=False)
    )
    kept, n, vertex_index = largest_component(both)
    assert n == 3 and len(kept.faces) == len(big.faces)
    assert np.array_equal(kept.vertices, both.vertices[vertex_index])
    sub, index = keep_faces(both, np.arange(len(both.faces)) < len(big.faces))
    assert np.array_equal(sub.faces, kept.faces) and np.array_equal(index, vertex_index)
    cleaned, dropped = drop_slivers(both, 1e-5)  # the 0.01 mm ball encloses ~4e-6 mm^3
    assert dropped == 1 and len(cleaned.faces) == len(big.faces) + len(small.faces)
    stats = surface_stats(both)
    assert stats["n_components"] == 3 and stats["solid_pieces"] == 3 and stats["cavities"] == 0
    assert stats["genus"] == 0 and stats["euler_characteristic"] == 6 and stats["closed"]
    assert stats["volume_mm3"] == pytest.approx(both.volume, rel=1e-12)


def test_slivers_dropped_in_place_as_by_copy():
    big, small, tiny = sphere(2.0, 48), sphere(0.5, 24), sphere(0.01, 8)
    small.apply_translation([5.0, 0.0, 0.0])
    tiny.apply_translation([0.0, 5.0, 0.0])
    # the sliver between the two kept pieces: compaction must move the second one forward
    surface = trimesh.util.concatenate([big, tiny, small])
    copied, n, labels, (vol, area) = drop_slivers(surface, 1e-5, return_components=True)
    work = trimesh.Trimesh(surface.vertices.copy(), surface.faces.copy(), process=False)
    packed, n2, labels2, (vol2, area2) = drop_slivers(work, 1e-5, return_components=True, in_place=True)
    assert n == n2 == 1
    assert np.array_equal(packed.faces, copied.faces) and np.array_equal(packed.vertices, copied.vertices)
    assert np.array_equal(labels, labels2) and np.array_equal(vol, vol2) and np.array_equal(area, area2)
    # the components' sums, block by block, are the per-face measures summed by label
    fv, fa = face_volumes_areas(packed)
    assert np.allclose(vol, np.bincount(labels, weights=fv), rtol=1e-12, atol=0)
    assert np.allclose(area, np.bincount(labels, weights=fa), rtol=1e-12, atol=0)
    assert np.allclose(component_volumes_areas(packed, labels)[0], vol, rtol=1e-12, atol=0)
    assert vol == pytest.approx([big.volume, small.volume], rel=1e-12)
    # (the centre of the measures moved with the dropped sliver: round-off only)
    assert surface_stats(packed, labels, closed=True, component_measures=(vol, area)) == pytest.approx(
        surface_stats(packed), rel=1e-12
    )
    with pytest.raises(ValueError, match="need the face_labels"):
        surface_stats(packed, component_measures=(vol, area))
    # without labels, as thin keeps its largest piece
    keep = np.arange(len(surface.faces)) % 3 > 0
    ref, _ = keep_faces(surface, keep)
    sub, none = keep_faces_in_place(trimesh.Trimesh(surface.vertices.copy(), surface.faces.copy(), process=False), keep)
    assert none is None and np.array_equal(sub.faces, ref.faces) and np.array_equal(sub.vertices, ref.vertices)


# ---------------------------------------------------------------- convert
def test_converters_keep_the_surface():
    m = sphere(1.0, 32)
    back = from_manifold(to_manifold(m))
    assert np.array_equal(back.faces, m.faces) and np.array_equal(back.vertices, m.vertices)
    ms = to_meshset(m)
    assert np.array_equal(from_meshset(ms).faces, m.faces)
    assert np.array_equal(from_meshset(ms).vertices, m.vertices)
    poly = to_polydata(m)
    assert poly.n_points == len(m.vertices) and poly.n_cells == len(m.faces)
    with pytest.raises(ValueError, match="holed is not a closed 2-manifold"):
        to_manifold(trimesh.Trimesh(m.vertices, m.faces[1:], process=False), "holed")


# ---------------------------------------------------------------- intersect
def test_self_intersecting_faces_of_a_fold():
    m = trimesh.creation.icosphere(subdivisions=3, radius=3.0)
    assert len(self_intersecting_faces(m)) == 0
    v = m.vertices.copy()
    v[0] *= -1.1  # one vertex pushed through the ball: its fan pierces the far side
    folded = trimesh.Trimesh(v, m.faces, process=False)
    hit = self_intersecting_faces(folded)
    assert len(hit) > 0
    fan = np.flatnonzero((m.faces == 0).any(axis=1))
    assert set(fan) & set(hit)
    # only the faces asked about are tested, among themselves
    assert len(self_intersecting_faces(folded, fan)) == 0
    assert len(self_intersecting_faces(folded, np.zeros(0, np.int64))) == 0


# ---------------------------------------------------------------- offset
def test_inward_offset_of_a_sphere():
    outer = orient_outward(sphere(5.0))
    inner = inner_cortical_surface(outer, 0.25, "ball")
    assert np.array_equal(inner.faces, outer.faces)
    r = np.linalg.norm(inner.vertices, axis=1)
    assert np.allclose(r, np.linalg.norm(outer.vertices, axis=1) - 0.25, atol=1e-3)
    assert len(self_intersecting_faces(inner)) == 0 and 0 < inner.volume < outer.volume
    with pytest.raises(ValueError, match="thickness must be positive"):
        inner_cortical_surface(outer, 0.0, "ball")


def test_orient_outward_inverts_and_rejects_holes():
    m = sphere(2.0, 32)
    m.invert()
    assert m.volume < 0
    out = orient_outward(m, "ball")
    assert out.volume > 0 and m.volume < 0  # a copy
    with pytest.raises(BoneError, match="ball: outer surface is not closed"):
        orient_outward(trimesh.Trimesh(m.vertices, m.faces[3:], process=False), "ball")


def test_angle_defects_sum_to_two_pi_chi():
    # Gauss-Bonnet holds exactly on any closed triangulation: sphere chi 2, torus 0, two-holed -2
    ball = from_manifold(Manifold.sphere(1.0, 40))
    torus = trimesh.creation.torus(2.0, 0.5, major_sections=48, minor_sections=24)
    a = from_manifold(to_manifold(torus))
    b = from_manifold(to_manifold(torus).translate((3.0, 0.0, 0.0)))
    two = from_manifold(to_manifold(a) + to_manifold(b))
    for mesh, chi in ((ball, 2), (torus, 0), (two, -2)):
        assert vertex_angle_defects(mesh).sum() == pytest.approx(2 * np.pi * chi, abs=1e-9)


def test_interior_connectivity_density_counts_the_handles_inside():
    from bonepipe.morphometry.mesh import interior_connectivity_density

    # a 10 x 10 x 2 mm plate with 8 holes: one piece, 8 handles, chi = 1 - 8; the estimate is
    # -chi = handles - pieces per volume (the one piece is negligible in a bone's network)
    holes = [Manifold.cylinder(4.0, 0.5, 0.5, 24).translate((x, y, -2.0)) for x in (-3, -1, 1, 3) for y in (-2, 2)]
    plate = Manifold.cube([10, 10, 2], center=True) - Manifold.batch_boolean(holes, manifold3d_add())
    network = from_manifold(plate)
    box = from_manifold(Manifold.cube([12, 12, 12], center=True))
    r = interior_connectivity_density(network, box, margin_mm=0.0, grid_mm=0.1)
    assert r["region_mm3"] == pytest.approx(12**3, rel=0.02)
    assert r["n_vertices"] == len(network.vertices)
    assert r["conn_d_mm3"] * r["region_mm3"] == pytest.approx(7.0, abs=1e-6)
    # the region deeper than 0.5 mm leaves out no plate vertex (the plate ends 1 mm from the wall)
    assert interior_connectivity_density(network, box, margin_mm=0.5)["n_vertices"] == len(network.vertices)
    assert np.isnan(interior_connectivity_density(network, box, margin_mm=7.0)["conn_d_mm3"])
    with pytest.raises(ValueError):
        interior_connectivity_density(network, box, margin_mm=-1.0)


def test_deep_region_slabs_is_the_whole_grid_transform_cut_in_slabs():
    import edt

    from bonepipe.mesh.rasterize import mesh_to_mask
    from bonepipe.morphometry.mesh import deep_region_slabs

    # a tilted torus (tube radius 1.5 mm): a curved bone whose box is mostly empty, cut into
    # slabs thinner than the tube so that the halo matters
    torus = trimesh.creation.torus(6.0, 1.5, major_sections=96, minor_sections=48)
    torus.apply_transform(trimesh.transformations.rotation_matrix(0.6, [1.0, 0.3, 0.0]))
    grid, depth = 0.1, 0.5
    lo = torus.bounds[0] - 2 * grid
    shape = tuple(int(np.ceil((torus.bounds[1][d] - lo[d]) / grid)) + 3 for d in range(3))
    whole = edt.edt(mesh_to_mask(torus, lo, shape, grid), anisotropy=(grid,) * 3, black_border=False) > depth
    slabbed = np.zeros(shape, bool)
    for z0, region, i0, j0 in deep_region_slabs(torus, depth, lo, shape, grid, slab=8):
        slabbed[i0 : i0 + region.shape[0], j0 : j0 + region.shape[1], z0 : z0 + region.shape[2]] = region
    assert np.array_equal(slabbed, whole)
    # the tube's core 0.5 mm in: a torus of tube radius 1.0 (Pappus), to the grid's resolution
    assert slabbed.sum() * grid**3 == pytest.approx(2 * np.pi**2 * 6.0 * 1.0**2, rel=0.02)


def manifold3d_add():
    from manifold3d import OpType

    return OpType.Add


def test_coincident_vertices_of_touching_pieces_are_moved_apart():
    """Two cubes touching at a corner through two distinct vertices: moved apart, each into its own cube,
    so trimesh's default (merging) reading stays closed and manifold."""
    from bonepipe.mesh.topology import separate_coincident_vertices

    a = trimesh.creation.box([1.0, 1.0, 1.0])
    b = trimesh.creation.box([1.0, 1.0, 1.0])
    b.apply_translation([1.0, 1.0, 1.0])  # a's corner (0.5, 0.5, 0.5) is b's corner
    m = trimesh.Trimesh(np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + 8]), process=False)
    merged = trimesh.Trimesh(m.vertices.copy(), m.faces.copy())  # what the default loader makes of it
    assert not merged.is_winding_consistent or len(merged.vertices) == 15
    volume = m.volume
    assert separate_coincident_vertices(m) == 1  # one copy moves, the other stays
    assert len(np.unique(m.vertices, axis=0)) == 16
    assert m.volume == pytest.approx(volume, rel=1e-3)
    moved = np.linalg.norm(m.vertices - np.vstack([a.vertices, b.vertices]), axis=1)
    assert np.count_nonzero(moved) == 1 and moved.max() < 2e-3
    again = trimesh.Trimesh(m.vertices.copy(), m.faces.copy())  # merging finds nothing to merge now
    assert len(again.vertices) == 16 and again.is_watertight
    assert separate_coincident_vertices(m) == 0


def test_vertices_closer_than_the_merge_tolerance_are_moved_apart():
    from bonepipe.mesh.topology import separate_coincident_vertices

    a = trimesh.creation.box([1.0, 1.0, 1.0])
    b = trimesh.creation.box([1.0, 1.0, 1.0])
    b.apply_translation([1.0, 1.0, 1.0 + 3e-10])  # 3e-10 mm apart: one vertex to a merging reader
    m = trimesh.Trimesh(np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + 8]), process=False)
    assert separate_coincident_vertices(m) == 1
    again = trimesh.Trimesh(m.vertices.copy(), m.faces.copy())
    assert len(again.vertices) == 16 and again.is_watertight


def test_copies_among_needle_faces_part_by_more_than_the_merge_tolerance():
    """Copies whose faces' other corners lie ~1e-6 mm away (a Boolean's round-off needles, as in a 35 %
    rib's marrow): 0.1 % of that is under trimesh's 1e-8 mm merge tolerance, so the move has a floor."""
    from bonepipe.mesh.topology import MIN_SEPARATION_MM, separate_coincident_vertices

    a = trimesh.creation.box([1e-6, 1e-6, 1e-6])
    b = a.copy()
    b.apply_translation([1e-6, 1e-6, 1e-6])
    m = trimesh.Trimesh(np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + 8]), process=False)
    before = m.vertices.copy()
    assert separate_coincident_vertices(m) == 1
    moved = np.linalg.norm(m.vertices - before, axis=1).max()
    assert MIN_SEPARATION_MM <= moved < 2 * MIN_SEPARATION_MM
    again = trimesh.Trimesh(m.vertices.copy(), m.faces.copy())
    assert len(again.vertices) == 16 and again.is_watertight


def test_copies_whose_faces_point_the_same_way_still_part():
    """Two identical fans stacked on one apex (the copies' centroids coincide): they still end apart."""
    from bonepipe.mesh.topology import separate_coincident_vertices

    a = trimesh.creation.cone(1.0, 1.0, sections=8)
    b = a.copy()
    b.apply_translation([0.0, 0.0, 0.0])
    m = trimesh.Trimesh(
        np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + len(a.vertices)]), process=False
    )
    assert separate_coincident_vertices(m) > 0
    q = np.round(m.vertices * 1e8)
    apex = np.flatnonzero(np.isclose(m.vertices[:, 2], m.vertices[:, 2].max(), atol=1e-2))
    assert len(np.unique(q[apex], axis=0)) == len(apex)


def test_copies_whose_corners_centre_on_them_still_part():
    """A copy whose faces are needles along one line through it (a real rib's marrow: its corners'
    centroid is its own position) moves toward its farthest corner, so the copies part."""
    from bonepipe.mesh.topology import separate_coincident_vertices

    vertices = np.array(
        [[-1e-6, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1e-6, 0.0, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 1e-3]]
    )
    p, a, b, q, r, t = range(6)
    faces = np.array([[p, r, a], [p, a, b], [a, q, b], [r, q, a], [p, b, q], [t, p, q]])
    m = trimesh.Trimesh(vertices.copy(), faces, process=False)
    assert separate_coincident_vertices(m) == 1
    assert len(np.unique(np.round(m.vertices * 1e8), axis=0)) == len(vertices)
    moved = m.vertices[b] - vertices[b]
    assert np.linalg.norm(moved) > 0 and moved[1] == moved[2] == 0  # along the needles' line


def _separated_on_whole_arrays(vertices, faces, fraction=1e-3):
    """The pinch-point move written over whole-mesh arrays (the form before the copies were held
    alone): the oracle of the compact one."""
    from bonepipe.mesh.topology import MERGE_DIGITS, MIN_SEPARATION_MM

    v = np.array(vertices, dtype=np.float64)
    q = np.round(v * 10.0**MERGE_DIGITS).astype(np.int64)
    key = q @ np.array([1, 1_000_003, 998_244_353], dtype=np.int64)
    order = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[order[1:]] == key[order[:-1]])
    same = same[(q[order[same]] == q[order[same + 1]]).all(axis=1)]
    if len(same) == 0:
        return v, 0
    rank = np.zeros(len(v))
    run = np.zeros(len(order), dtype=np.int64)
    for i in same:
        run[i + 1] = run[i] + 1
    rank[order] = run
    ids = np.unique(np.concatenate([order[same], order[same + 1]]))
    marked = np.zeros(len(v), bool)
    marked[ids] = True
    rows, cols = np.nonzero(marked[faces])
    vertex = faces[rows, cols]
    target, reach, count = np.zeros((len(v), 3)), np.zeros(len(v)), np.zeros(len(v))
    for o in (faces[rows, (cols + 1) % 3], faces[rows, (cols + 2) % 3]):
        np.add.at(target, vertex, v[o])
        np.add.at(reach, vertex, np.linalg.norm(v[o] - v[vertex], axis=1))
        np.add.at(count, vertex, 1.0)
    step = target[ids] / count[ids, None] - v[ids]
    length = np.linalg.norm(step, axis=1, keepdims=True)
    scale = rank[ids] * np.maximum(fraction * reach[ids] / count[ids], MIN_SEPARATION_MM)
    moved = v.copy()
    moved[ids] = v[ids] + scale[:, None] * step / np.where(length > 0, length, 1.0)
    return moved, int(np.count_nonzero(rank[ids]))


def test_separating_copies_in_blocks_matches_the_whole_array_form():
    """Boxes on a lattice, each with its own corners: up to eight copies meet at a lattice point, some
    3e-10 mm off (one position to a merging reader). The compact form, in blocks smaller than the mesh,
    moves the same vertices to the same bits as the whole-array form, and counts the same."""
    from bonepipe.mesh.topology import _separate_once

    rng = np.random.default_rng(5)
    cells = np.argwhere(rng.random((6, 6, 6)) < 0.45)
    box = trimesh.creation.box([1.0, 1.0, 1.0])
    vertices = np.vstack([box.vertices + c for c in cells])
    vertices[rng.random(len(vertices)) < 0.1] += 3e-10
    faces = np.vstack([box.faces + 8 * i for i in range(len(cells))])
    expected, n_expected = _separated_on_whole_arrays(vertices, faces)
    assert n_expected > len(cells)  # many copies, of several ranks
    for block in (7, 1000, 4_000_000):
        mesh = trimesh.Trimesh(vertices.copy(), faces.copy(), process=False)
        assert _separate_once(mesh, 1e-3, block=block)[0] == n_expected
        assert np.array_equal(np.asarray(mesh.vertices), expected)
    assert _separate_once(trimesh.Trimesh(expected, faces, process=False), 1e-3)[0] < n_expected


def _touching_boxes(extra_at=None):
    """Two unit boxes touching at a corner through two vertices; with ``extra_at``, a third box whose
    first corner lies there."""
    boxes = [trimesh.creation.box([1.0, 1.0, 1.0]) for _ in range(2 if extra_at is None else 3)]
    boxes[1].apply_translation([1.0, 1.0, 1.0])
    if extra_at is not None:
        boxes[2].apply_translation(np.asarray(extra_at) - boxes[2].vertices[0])
    vertices = np.vstack([b.vertices for b in boxes])
    faces = np.vstack([b.faces + 8 * i for i, b in enumerate(boxes)])
    return trimesh.Trimesh(vertices, faces, process=False)


@pytest.mark.parametrize("meets", [False, True])
def test_a_moved_copy_meeting_another_is_found_as_a_whole_pass_finds_it(meets):
    """After a pass, asking only the moved vertices whether they meet another gives the answer a
    second whole pass over every vertex gives: no, and yes where a box has a corner just where the
    moved copy lands."""
    from bonepipe.mesh.topology import _meets_another, _separate_once, separate_coincident_vertices

    probe = _touching_boxes()
    _, moved, _, _ = _separate_once(probe, 1e-3)
    mesh = _touching_boxes(probe.vertices[moved[0]] if meets else None)
    n, moved, sorted_key, order = _separate_once(mesh, 1e-3)
    assert n == len(moved) == 1
    again = _separate_once(trimesh.Trimesh(mesh.vertices.copy(), mesh.faces, process=False), 1e-3)[0]
    assert (again > 0) == meets
    assert _meets_another(np.asarray(mesh.vertices), moved, sorted_key, order) == meets
    # and the whole move parts them all, as pass after pass over every vertex would
    mesh = _touching_boxes(probe.vertices[moved[0]] if meets else None)
    assert separate_coincident_vertices(mesh) == 1 + again
    assert len(np.unique(np.round(mesh.vertices * 1e8), axis=0)) == len(mesh.vertices)


def test_keep_face_arrays_is_keep_faces_on_arrays_in_either_index_type():
    from bonepipe.mesh.topology import _keep_face_arrays, keep_face_arrays, keep_faces

    mesh = trimesh.creation.icosphere(subdivisions=3)
    keep = np.random.default_rng(1).random(len(mesh.faces)) < 0.3
    sub, vertex_index = keep_faces(mesh, keep)
    for dtype in (np.int32, np.int64):
        v, f = keep_face_arrays(np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype), keep)
        assert f.dtype == dtype
        assert np.array_equal(v, sub.vertices) and np.array_equal(f, sub.faces)
        assert np.array_equal(v, np.asarray(mesh.vertices)[vertex_index])
        # the compiled loops are the Python ones
        pv, pf = _keep_face_arrays.py_func(np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype), keep)
        assert np.array_equal(pv, v) and np.array_equal(pf, f)
    v, f = keep_face_arrays(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.zeros(len(mesh.faces), bool))
    assert v.shape == (0, 3) and f.shape == (0, 3)


def test_any_corner_and_all_corners_are_the_row_reductions():
    from bonepipe.mesh.topology import all_corners, any_corner

    rng = np.random.default_rng(5)
    flags = rng.random(1000) < 0.3
    faces = rng.integers(0, 1000, (5000, 3))
    assert np.array_equal(any_corner(flags, faces), flags[faces].any(axis=1))
    assert np.array_equal(all_corners(flags, faces), flags[faces].all(axis=1))


def test_point_bounds_are_numpys_minima_and_maxima():
    from bonepipe.mesh.measure import point_bounds

    rng = np.random.default_rng(8)
    for n in (1, 2, 7, 10_000):
        v = rng.normal(size=(n, 3)) * [1.0, 100.0, 1e-3] + [0.0, -50.0, 1107.2]
        lo, hi = point_bounds(v)
        assert np.array_equal(lo, v.min(axis=0)) and np.array_equal(hi, v.max(axis=0))
    lo, hi = point_bounds(np.asarray([[0, 5, -3], [2, -1, 4]], np.float32))  # as stored, float32
    assert lo.tolist() == [0, -1, -3] and hi.tolist() == [2, 5, 4]
    with pytest.raises(ValueError, match="non-empty"):
        point_bounds(np.zeros((0, 3)))
