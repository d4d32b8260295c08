"""Unit tests per stage on small inputs with known answers."""

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold

from bonepipe import assemble, boolean, clip, field, iso, meshutil, prepare, repair, thin, validate, voxelize


def sphere(r, n=96):
    return meshutil.from_manifold(Manifold.sphere(r, n))


# ---------------------------------------------------------------- prepare
def test_inner_surface_of_sphere_is_offset_by_thickness():
    outer, inner, info = prepare.prepare_bone(sphere(5.0), 0.25, "ball")
    r_inner = np.linalg.norm(inner.vertices, axis=1)
    r_outer = np.linalg.norm(outer.vertices, axis=1)
    assert np.allclose(r_outer - r_inner, 0.25, atol=1e-3)
    assert info["shell_volume_over_area_thickness"] == pytest.approx(1 - 0.25 / 5.0, rel=0.01)
    assert prepare.count_self_intersections(inner) == 0


def test_posterior_volume_fraction_is_the_volume_behind_the_plane():
    # render draws what lies at y <= the outer box's centre; prepare records that share of TV
    _, _, info = prepare.prepare_bone(sphere(5.0), 0.25, "ball")
    assert info["posterior_volume_fraction"] == pytest.approx(0.5, abs=1e-3)
    box = meshutil.from_manifold(Manifold.cube([4.0, 10.0, 2.0]))  # y from 0 to 10
    assert prepare.posterior_volume_fraction(box, 2.5) == pytest.approx(0.25)
    assert prepare.posterior_volume_fraction(box, -1.0) == 0.0
    assert prepare.posterior_volume_fraction(box, 11.0) == pytest.approx(1.0)


def test_largest_slab_area_fraction_of_a_box():
    # a 4 x 4 x 10 mm box in 2.5 mm slabs: the bottom slab holds the bottom face (16 of 192 mm^2)
    # and its share of the sides (40 mm^2 of the 160 mm^2 by face centroids, near enough)
    box = meshutil.from_manifold(Manifold.cube([4.0, 4.0, 10.0]).refine_to_length(0.5))
    share = prepare.largest_slab_area_fraction(box, 2.5)
    assert share == pytest.approx((16 + 40) / 192, abs=0.02)
    assert prepare.largest_slab_area_fraction(box, 100.0) == pytest.approx(1.0)
    _, _, info = prepare.prepare_bone(sphere(5.0), 0.25, "ball")
    assert 0 < info["slab_area_fraction"] <= 1
    with pytest.raises(ValueError):
        prepare.largest_slab_area_fraction(box, 0.0)


def test_prepare_orients_outward_and_converts_metres(tmp_path):
    m = sphere(0.005)  # 5 mm in metres
    m.invert()
    path = tmp_path / "b.stl"
    m.export(path)
    loaded = meshutil.load_mesh(path, "m")
    outer, inner, _ = prepare.prepare_bone(loaded, 0.25, "ball")
    assert outer.volume == pytest.approx(4 / 3 * np.pi * 125, rel=0.01)
    assert inner.volume < outer.volume


def test_prepare_rejects_open_surface_naming_bone():
    m = sphere(5.0)
    holed = trimesh.Trimesh(m.vertices, m.faces[10:], process=False)
    with pytest.raises(ValueError, match="rib_L3: outer surface is not closed"):
        prepare.prepare_bone(holed, 0.25, "rib_L3")


def test_ply_written_in_float32_only_when_lossless(tmp_path):
    exact = sphere(5.0)
    exact.vertices = exact.vertices.astype(np.float32).astype(np.float64)
    fine = trimesh.Trimesh(exact.vertices + 1e-9, exact.faces, process=False)
    for mesh, word in ((exact, b"property float x"), (fine, b"property double x")):
        path = tmp_path / "m.ply"
        meshutil.save_mesh(mesh, path)
        assert word in path.read_bytes()[:400]
        back = meshutil.load_mesh(path)
        assert back.vertices.dtype == np.float64
        assert np.array_equal(back.vertices, mesh.vertices) and np.array_equal(back.faces, mesh.faces)
    assert (tmp_path / "m.ply").stat().st_size > len(exact.vertices) * 24


def test_load_mesh_errors(tmp_path):
    with pytest.raises(ValueError, match="file not found"):
        meshutil.load_mesh(tmp_path / "none.stl")
    bad = tmp_path / "bad.xyz"
    bad.write_text("x")
    with pytest.raises(ValueError, match="unsupported"):
        meshutil.load_mesh(bad)
    with pytest.raises(ValueError, match="units"):
        meshutil.load_mesh(bad.with_suffix(".stl"), "inch")


def test_too_thin_bone_is_a_clear_error():
    plate = meshutil.from_manifold(Manifold.cube([10, 10, 0.3], center=True))
    with pytest.raises(ValueError, match="plate"):
        prepare.prepare_bone(plate, 0.25, "plate")


# ---------------------------------------------------------------- iso + clip
@pytest.fixture(scope="module")
def cube_field():
    q, theta = field.wave_vectors(500, 0.75, seed=11)
    G = field.field_grid(np.zeros(3), (60, 60, 60), 0.2, q, theta)
    return G, q, theta


@pytest.mark.parametrize("D", [0.3, 0.5])
def test_iso_surface_closed_with_expected_volume(cube_field, D):
    # at 0.2 mm (3.75 samples per 0.75 mm wavelength) marching cubes cuts the corners of the
    # convex solid blobs of a D < 0.5 cut (measured: 0.255 for D = 0.3), so check on a 0.1 mm grid
    _, q, theta = cube_field
    G = field.field_grid(np.zeros(3), (100, 100, 100), 0.1, q, theta, threads=2)
    mesh = iso.extract_isosurface(G, np.zeros(3), 0.1, field.iso_level(D))
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    box = (99 * 0.1) ** 3
    assert mesh.volume / box == pytest.approx(D, abs=0.02)


def test_iso_surface_from_a_padded_fortran_grid_is_the_same(cube_field):
    # the iso rule pads the grid once, in Fortran order, and contours it without a copy
    G, _, _ = cube_field
    level = field.iso_level(0.3)
    a = iso.extract_isosurface(G.copy(), np.zeros(3), 0.2, level)
    padded = iso.padded_grid(G)
    assert padded.flags.f_contiguous and padded.shape == tuple(n + 2 for n in G.shape)
    b = iso.extract_isosurface(padded, np.full(3, -0.2), 0.2, level, pad=False)
    assert np.array_equal(a.faces, b.faces)
    assert np.allclose(a.vertices, b.vertices, rtol=0, atol=1e-12)


def test_iso_surface_area_density_matches_excursion_theory():
    # S_V = 2.309 exp(-u^2/2) / L (grf-excursion-sets.md); fine grid for marching cubes accuracy
    L = 2.0
    q, theta = field.wave_vectors(2000, L, seed=5)
    n, h = 100, 0.1
    G = field.field_grid(np.zeros(3), (n, n, n), h, q, theta, threads=2)
    for u in (-0.5, 0.0, 0.5):
        mesh = iso.extract_isosurface(G, np.zeros(3), h, u)
        side = (n - 1) * h
        # remove the closing faces on the box boundary (they lie on the box faces)
        c = mesh.triangles_center
        interior = np.all((c > 1e-6) & (c < side - 1e-6), axis=1)
        s_v = mesh.area_faces[interior].sum() / side**3
        assert s_v == pytest.approx(2.309 * np.exp(-u * u / 2) / L, rel=0.03)


def test_clip_to_sphere_keeps_largest_piece_and_flags_anchor(cube_field):
    G, _, _ = cube_field
    solid = iso.extract_isosurface(G, np.zeros(3), 0.2, field.iso_level(0.5))
    ball = meshutil.from_manifold(Manifold.sphere(4.0, 64).translate([5.9, 5.9, 5.9]))
    cut, flags, info = clip.clip_to_bone(solid, ball, "ball")
    assert cut.is_watertight and cut.volume > 0
    assert info["n_components"] >= 1
    assert cut.volume == pytest.approx(info["volume_kept_mm3"])
    assert 0.4 < cut.volume / ball.volume < 0.6
    # flagged vertices lie on the sphere of radius 4
    r = np.linalg.norm(cut.vertices[flags] - 5.9, axis=1)
    assert flags.any() and np.allclose(r, 4.0, atol=0.02)
    assert np.all(np.linalg.norm(cut.vertices - 5.9, axis=1) <= 4.0 + 1e-3)


# ---------------------------------------------------------------- repair
def test_repair_closes_holes_and_reports_topology():
    rod = meshutil.from_manifold(Manifold.cylinder(2, 3, 3, 64).refine_to_length(0.3))
    holed = trimesh.Trimesh(rod.vertices, np.delete(rod.faces, [5, 6, 40, 41, 900], axis=0), process=False)
    assert not holed.is_watertight
    fixed, _, report = repair.repair_mesh(holed, None, "rod")
    assert report["repaired"]
    assert fixed.is_watertight and fixed.volume > 0
    assert repair.is_clean(repair.check_mesh(fixed))
    assert report["genus"] == 0 and report["euler_characteristic"] == 2
    assert fixed.volume == pytest.approx(rod.volume, rel=0.02)


def test_repair_leaves_clean_mesh_alone():
    m = sphere(3.0)
    out, _, report = repair.repair_mesh(m, np.zeros(len(m.vertices), bool), "ball")
    assert not report["repaired"] and out is m


# ---------------------------------------------------------------- thin
def test_thinning_rules():
    T = np.array([0.1, 0.2, 0.5])
    assert np.allclose(thin.thinning_displacement(T, 0.15, "above_target"), [0, 0.025, 0.175])
    assert np.allclose(thin.thinning_displacement(T, 0.15, "proportional", 0.4), 0.3 * T)
    with pytest.raises(ValueError):
        thin.thinning_displacement(T, 0.15, "melt")


def test_shape_diameter_of_rod_is_its_diameter():
    rod = meshutil.from_manifold(Manifold.cylinder(20, 1.0, 1.0, 64).refine_to_length(0.3))
    sdf = thin.shape_diameter(rod, 120, 120)
    mid = np.abs(rod.vertices[:, 2] - 10) < 5
    # rays tilted along the axis are longer than the diameter: the SDF reads a little high
    assert 2.0 < np.median(sdf[mid]) < 2.4  # measured 2.23 (120 rays, 120 deg)


def test_shape_diameter_ignores_the_cone_as_documented():
    # PyMeshLab 2025.07 ignores cone_amplitude (thin.py's docstring says so); if a
    # new PyMeshLab honours it, this fails and the docstring and calibration need a look
    rod = meshutil.from_manifold(Manifold.cylinder(6, 0.5, 0.5, 32).refine_to_length(0.3))
    assert np.array_equal(thin.shape_diameter(rod, 30, 60), thin.shape_diameter(rod, 30, 150))
    with pytest.raises(ValueError):
        thin.shape_diameter(rod, 30, 180)


def test_shape_diameter_depends_on_position_as_documented():
    # PyMeshLab 2025.07 weights each ray by 1 / (angle between the ray and the face's
    # barycentre taken as a vector from the world origin), so the same rod reads differently
    # where it sits (thin.py's docstring says so; measured 0.87-1.12 mm for a 1 mm rod). If a
    # new PyMeshLab makes the SDF translation invariant, this fails and the thinning
    # calibration needs a look
    rod = meshutil.from_manifold(Manifold.cylinder(6, 0.5, 0.5, 32).refine_to_length(0.3))
    mid = np.abs(rod.vertices[:, 2] - 3) < 1
    medians = []
    for shift in ((0, 0, 0), (0, 0, 100), (100, 0, 0)):
        moved = rod.copy()
        moved.apply_translation(shift)
        medians.append(np.median(thin.shape_diameter(moved, 120)[mid]))
    assert max(medians) / min(medians) > 1.1
    assert all(0.7 < m < 1.3 for m in medians)


@pytest.fixture(scope="module")
def egg_pipeline(egg_bone):
    outer, inner, anchor, _ = egg_bone
    f = field.generate_field(inner, seed=field.bone_seed(1, "egg"), n_waves=500, spectral_width=0.15)
    solid = iso.extract_isosurface(f["G"], f["origin_mm"], f["spacing_mm"], field.iso_level(0.5))
    cut, flags, _ = clip.clip_to_bone(solid, anchor, "egg")
    cut, flags, _ = repair.repair_mesh(cut, flags, "egg")
    thinned, info = thin.thin_trabecular(cut, flags, anchor, f["q"], f["theta"], field.iso_level(0.5),
                                         0.15, "proportional", 0.45, rays=60)
    return outer, inner, anchor, cut, thinned, info


def test_thinning_reduces_volume_and_stays_manifold(egg_pipeline):
    _, _, anchor, cut, thinned, info = egg_pipeline
    assert thinned.is_watertight and thinned.volume > 0
    assert repair.is_clean(repair.check_mesh(thinned))
    # struts keep ~45 % of their thickness: volume drops to roughly 0.2-0.5 of the raw cut
    assert 0.15 < thinned.volume / cut.volume < 0.6
    assert info["displacement_max_mm"] > 0
    outside = meshutil.to_manifold(thinned) - meshutil.to_manifold(anchor)
    # the cut follows the anchor voxelized on the 0.1 mm grid: nothing beyond it but slivers
    # thinner than a tenth of a grid cell
    assert outside.volume() < 1e-3 * thinned.volume
    if not outside.is_empty():
        assert outside.volume() / (0.5 * outside.surface_area()) < 0.01  # mean sliver thickness (mm)


@pytest.fixture(scope="module")
def egg_thinning_args(egg_bone):
    """thinned_surface's arguments for the egg: its field surface moved in by 0.02 mm, 0.1 mm grid."""
    _, inner, anchor, _ = egg_bone
    f = field.generate_field(inner, seed=field.bone_seed(1, "egg"), n_waves=200)
    solid = iso.extract_isosurface(f["G"], f["origin_mm"], f["spacing_mm"], field.iso_level(0.5))
    d = np.full(len(solid.vertices), 0.02)
    return solid, d, anchor, f["q"], f["theta"], field.iso_level(0.5), 0.1


def test_thinned_surface_is_the_same_slab_by_slab(egg_thinning_args):
    # slabs of 5 planes against one slab: the joined surface is the same closed surface
    args = egg_thinning_args
    one, closed_one = thin.thinned_surface(*args, slab=10_000)
    many, closed_many = thin.thinned_surface(*args, slab=5)
    assert closed_one and closed_many
    assert len(many.faces) == len(one.faces) and len(many.vertices) == len(one.vertices)
    # the field blocks differ, so its values differ within the NUFFT tolerance (1e-7)
    assert many.volume == pytest.approx(one.volume, rel=1e-6)
    assert many.area == pytest.approx(one.area, rel=1e-6)


def test_thinned_surface_is_the_same_on_more_threads(egg_thinning_args):
    # the boxes of a slab evaluated on three threads: the same surface, bit for bit
    args = egg_thinning_args
    one, _ = thin.thinned_surface(*args, block=24, slab=40)
    three, _ = thin.thinned_surface(*args, block=24, slab=40, threads=3)
    assert np.array_equal(one.faces, three.faces)
    assert np.array_equal(one.vertices, three.vertices)


# ---------------------------------------------------------------- assemble, voxelize, validate
@pytest.fixture(scope="module")
def egg_assembled(egg_pipeline):
    outer, inner, _, _, thinned, _ = egg_pipeline
    meshes, info = assemble.assemble_bone(outer, inner, thinned, "egg")
    return outer, inner, meshes, info


def test_assembly_volumes_add_up(egg_assembled):
    outer, inner, m, info = egg_assembled
    for name in ("cortical", "trabecular", "bone", "marrow"):
        assert m[name].is_watertight, name
    v = {k: m[k].volume for k in m}
    assert v["cortical"] == pytest.approx(outer.volume - inner.volume, rel=1e-6)
    assert v["trabecular"] + v["marrow"] == pytest.approx(inner.volume, rel=1e-6)
    assert v["bone"] == pytest.approx(v["cortical"] + v["trabecular"], rel=1e-6)
    assert info["bone"]["solid_pieces"] == 1  # trabeculae fused to the cortex
    # the bone's measures, put together from its two parts, are those of the joined surface
    whole = meshutil.surface_stats(m["bone"])
    for key, value in whole.items():
        assert info["bone"][key] == pytest.approx(value, rel=1e-9), key
    outside = meshutil.to_manifold(m["trabecular"]) - meshutil.to_manifold(inner)
    assert outside.volume() < 1e-4  # float32 round-off only


def test_assembly_in_a_band_equals_whole_booleans(egg_pipeline, monkeypatch):
    # the egg's surfaces are small: force the band path and compare with the whole Booleans
    from bonepipe import boolean

    outer, inner, _, _, thinned, _ = egg_pipeline
    whole, _ = assemble.assemble_bone(outer, inner, thinned, "egg")
    original = boolean.banded_booleans
    monkeypatch.setattr(assemble, "banded_booleans", lambda *a, **k: original(*a, **k, min_faces=0))
    band, info = assemble.assemble_bone(outer, inner, thinned, "egg")
    assert info["boolean"]["path"] == "band"
    for name in ("trabecular", "marrow", "bone"):
        assert meshutil.is_closed_oriented(band[name]), name
        assert len(band[name].faces) == len(whole[name].faces), name
        assert band[name].volume == pytest.approx(whole[name].volume, rel=1e-7), name
        assert band[name].area == pytest.approx(whole[name].area, rel=1e-7), name
    assert abs(info["boolean"]["partition_error_mm3"]) < 1e-6 * inner.volume


def test_labels_are_the_same_slab_by_slab(egg_assembled):
    outer, inner, m, _ = egg_assembled
    one, o1 = voxelize.voxelize_labels(outer, inner, m["trabecular"], 0.05, slab=100_000)
    many, o2 = voxelize.voxelize_labels(outer, inner, m["trabecular"], 0.05, slab=7)
    assert np.array_equal(o1, o2) and np.array_equal(one, many)


def test_labels_agree_with_meshes_and_affine(egg_assembled, tmp_path):
    import nibabel as nib

    outer, inner, m, _ = egg_assembled
    labels, origin = voxelize.voxelize_labels(outer, inner, m["trabecular"], 0.05)
    vols = voxelize.label_volumes_mm3(labels, 0.05)
    assert vols["cortical"] == pytest.approx(m["cortical"].volume, rel=0.03)
    assert vols["trabecular"] == pytest.approx(m["trabecular"].volume, rel=0.03)
    assert vols["marrow"] == pytest.approx(m["marrow"].volume, rel=0.03)
    path = tmp_path / "labels.nii.gz"
    voxelize.save_labels_nifti(labels, origin, 0.05, path)
    img = nib.load(path)
    assert np.array_equal(np.asarray(img.dataobj), labels)
    ijk = np.array([3, 4, 5, 1])
    las = origin + 0.05 * ijk[:3]
    assert np.allclose(img.affine @ ijk, [-las[0], las[1], las[2], 1])
    assert img.header.get_xyzt_units()[0] == "mm"


def test_voxelized_sphere_volume():
    ball = sphere(3.0, 128)
    inner = sphere(2.75, 128)
    trab = sphere(1.0, 64)
    labels, _ = voxelize.voxelize_labels(ball, inner, trab, 0.05)
    vols = voxelize.label_volumes_mm3(labels, 0.05)
    assert vols["trabecular"] == pytest.approx(4 / 3 * np.pi, rel=0.02)
    assert vols["cortical"] == pytest.approx(ball.volume - inner.volume, rel=0.02)


def test_mesh_morphometry_analytic():
    inner = meshutil.from_manifold(Manifold.cube([10, 10, 10], center=True))
    torus_like = Manifold.cube([4, 4, 1], center=True) - Manifold.cube([2, 2, 2], center=True)  # a square ring
    trab = meshutil.from_manifold(torus_like)
    marrow = meshutil.from_manifold(meshutil.to_manifold(inner) - torus_like)
    m = validate.mesh_morphometry(inner, trab, marrow)
    assert m["TV"] == pytest.approx(1000)
    assert m["BV"] == pytest.approx(12)
    assert m["BV/TV"] == pytest.approx(1.2)
    area = 2 * 12 + 4 * 4 * 1 + 4 * 2 * 1
    assert m["BS"] == pytest.approx(area)
    assert m["BS/BV"] == pytest.approx(area / 12)
    assert m["genus"] == 1
    assert m["Conn.D"] == pytest.approx(1 / 1000)
    assert m["Conn.D_genus_per_BV"] == pytest.approx(1 / 12)


def test_bs_excludes_the_fused_interface():
    inner = meshutil.from_manifold(Manifold.cube([10, 10, 10], center=True))
    slab = Manifold.cube([10, 10, 1], center=True)  # spans the TV wall to wall
    trab = meshutil.from_manifold(slab)
    marrow = meshutil.from_manifold(meshutil.to_manifold(inner) - slab)
    m = validate.mesh_morphometry(inner, trab, marrow)
    assert m["BS"] == pytest.approx(200.0)  # two faces of 10 x 10; the four cut sides are cortex


def test_mesh_and_voxel_metrics_agree_at_fine_voxels(egg_assembled):
    # where both are exact: BV/TV within 2 %, BS/TV within 10 % (BoneJ's marching cubes on voxels
    # reads a little high; both count the bone cut by the cube walls, as BoneJ's padded stack does)
    _, inner, m, _ = egg_assembled
    centres = validate.subvolume_centres(inner, 1.0, 2, seed=4)
    assert len(centres) >= 1
    subs = validate.subvolume_morphometry(m["trabecular"], centres, 1.0, 0.02)
    for s in subs:
        assert s["BV/TV_%"] == pytest.approx(s["mesh_BV/TV_%"], rel=0.02)
        assert s["BS/TV_mm-1"] == pytest.approx(s["mesh_BS+walls/TV_mm-1"], rel=0.10)
        assert s["voxel_size_mm"] == 0.02


def test_face_components_in_blocks_equal_one_graph_search():
    import scipy.sparse
    import scipy.sparse.csgraph

    rng = np.random.default_rng(3)
    # random faces share vertices across every block: the joins are exercised hardest
    for n_vertices, n_faces, block in ((1000, 300, 37), (100_000, 40_000, 5_000), (50, 2_000, 100)):
        faces = rng.integers(0, n_vertices, (n_faces, 3))
        rows = np.concatenate([faces[:, 0], faces[:, 1]])
        cols = np.concatenate([faces[:, 1], faces[:, 2]])
        graph = scipy.sparse.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n_vertices, n_vertices))
        _, vertex_labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
        _, expected = np.unique(vertex_labels[faces[:, 0]], return_inverse=True)
        assert np.array_equal(meshutil.face_components(faces, n_vertices, block=block), expected)
        assert np.array_equal(meshutil.face_components(faces, n_vertices), expected)
    # two spheres, faces interleaved across blocks
    a, b = sphere(1.0, 24), sphere(1.0, 24)
    faces = np.vstack([a.faces, b.faces + len(a.vertices)])[rng.permutation(len(a.faces) * 2)]
    labels = meshutil.face_components(faces, 2 * len(a.vertices), block=50)
    assert np.array_equal(labels, (faces[:, 0] >= len(a.vertices)).astype(int))


def test_unique_edges_volume_area_match_trimesh():
    m = sphere(1.5, 40)
    e = meshutil.unique_edges(m.faces, len(m.vertices))
    assert np.array_equal(e, np.unique(np.sort(m.edges_unique, axis=1), axis=0))
    assert meshutil.mesh_volume(m) == pytest.approx(m.volume, rel=1e-12)
    assert meshutil.mesh_area(m) == pytest.approx(m.area, rel=1e-12)


def test_smoothing_on_mesh_is_the_one_ring_mean():
    m = sphere(1.0, 24)
    rng = np.random.default_rng(3)
    x = rng.random(len(m.vertices))
    got = thin.smooth_on_mesh(x, m, 1)
    nbrs = [[] for _ in range(len(x))]
    for a, b in m.edges_unique:
        nbrs[a].append(b)
        nbrs[b].append(a)
    want = np.array([(x[i] + x[nb].sum()) / (len(nb) + 1) for i, nb in enumerate(nbrs)])
    assert np.allclose(got, want, rtol=1e-12)


def test_winding_numbers_of_many_points_at_once():
    ball = sphere(2.0, 48)
    pts = np.array([[0.0, 0.0, 0.0], [0.3, -1.2, 0.5], [3.0, 0.0, 0.0], [0.0, 2.5, -2.5]])
    v, f = np.asarray(ball.vertices), np.asarray(ball.faces)
    assert boolean.winding_numbers(pts, v, f).tolist() == [1, 1, 0, 0]
    assert boolean.winding_numbers(pts, v, f[:, ::-1], pairs_per_block=7).tolist() == [-1, -1, 0, 0]
    assert boolean.winding_numbers(pts[1], v, f).tolist() == [1]  # one point, as a 3-vector


@pytest.mark.parametrize("lo", [(-1.0, -2.5, 0.3), (-4.0, -4.0, -4.0), (1.5, 1.2, -0.7)])
def test_box_measures_equal_the_boolean(lo):
    # a cube partly outside (first, last) or wholly around (middle) a polyhedral sphere: the
    # column integrals give the Boolean's volume, inner area and wall area exactly (to the
    # float32 round-off of manifold3d's output)
    ball = Manifold.sphere(2.0, 64)
    mesh = meshutil.from_manifold(ball)
    edge = 8.0 if lo[0] == -4.0 else 2.0
    piece = meshutil.from_manifold(ball ^ Manifold.cube([edge] * 3).translate(lo))
    got = validate.box_measures(mesh, lo, edge)
    assert got["volume_mm3"] == pytest.approx(piece.volume, rel=1e-6)
    assert got["surface_mm2"] + got["walls_mm2"] == pytest.approx(piece.area, rel=1e-6)
    on_walls = 0.0
    for d in range(3):
        for w in (lo[d], lo[d] + edge):
            on = np.all(np.abs(piece.triangles[:, :, d] - w) < 1e-6, axis=1)
            on_walls += piece.area_faces[on].sum()
    assert got["walls_mm2"] == pytest.approx(on_walls, rel=1e-6, abs=1e-9)


def test_box_mask_is_exact_point_in_polyhedron():
    # convex polyhedron: a voxel centre is inside iff it is behind every face plane
    mesh = meshutil.from_manifold(Manifold.sphere(1.0, 24))
    lo, n, h = np.array([-0.55, -1.2, -0.9]), 60, 0.025
    mask = validate.box_mask(mesh, lo, n, h)
    g = lo + h * (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1) + 0.5)
    normals = mesh.face_normals
    offsets = (normals * mesh.triangles[:, 0]).sum(1)
    inside = np.all(g.reshape(-1, 3) @ normals.T < offsets, axis=1).reshape(n, n, n)
    assert mask.any() and (~mask).any()
    assert np.array_equal(mask, inside)


def test_label_morphometry_matches_mesh_volume_fraction(egg_assembled):
    outer, inner, m, _ = egg_assembled
    labels, _ = voxelize.voxelize_labels(outer, inner, m["trabecular"], 0.05)
    vox = validate.label_morphometry(labels, 0.05)
    mesh = validate.mesh_morphometry(inner, m["trabecular"], m["marrow"])
    assert vox["BV/TV_%"] == pytest.approx(mesh["BV/TV"], rel=0.03)
    assert vox["Tb.Th_mm"] > 0 and vox["Tb.Sp_mm"] > vox["Tb.Th_mm"]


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
    monkeypatch.setattr(repair, "_local_repair", lambda *a, **k: None)  # the local patch fails too
    out, _, report = repair.repair_mesh(m, None, "ball")
    assert out is m and report["residual_self_intersecting_faces"] == 2
    assert out.is_watertight


def test_repair_patches_a_local_defect_locally():
    import trimesh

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
    out, out_flags, report = repair.repair_mesh(folded, flags, "ball", max_round_off_fraction=0.05,
                                                cut_radius_mm=None)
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


def test_fill_loop_least_area_triangulation_of_a_regular_polygon():
    n, r = 12, 2.0
    t = 2 * np.pi * np.arange(n) / n
    p = np.column_stack([r * np.cos(t), r * np.sin(t), np.zeros(n)])
    tri = meshutil.fill_loop(p)
    assert tri.shape == (n - 2, 3)
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    normal_z = np.cross(b - a, c - a)[:, 2]
    assert np.all(normal_z > 0)  # the polygon's (counter-clockwise) order is kept
    assert 0.5 * normal_z.sum() == pytest.approx(0.5 * n * r**2 * np.sin(2 * np.pi / n), rel=1e-12)
    # a forbidden chord is never used; forbidding all of a vertex's chords still leaves a fan elsewhere
    forbidden = np.zeros((n, n), bool)
    forbidden[0, 2:n - 1] = forbidden[2:n - 1, 0] = True
    tri2 = meshutil.fill_loop(p, forbidden)
    edges = {tuple(sorted(e)) for t3 in tri2 for e in ((t3[0], t3[1]), (t3[1], t3[2]), (t3[0], t3[2]))}
    assert not any((0, k) in edges for k in range(2, n - 1))
    # a non-planar loop (a saddle) is still filled with n - 2 triangles
    p[:, 2] = 0.5 * np.cos(2 * t)
    assert meshutil.fill_loop(p).shape == (n - 2, 3)
    with pytest.raises(ValueError):
        meshutil.fill_loop(p[:2])


def test_local_repair_refills_holes_without_new_vertices():
    m = sphere(3.0)
    bad = np.array([0, 10, 11, 500])
    out, _ = repair._local_repair(m, None, bad)
    assert meshutil.is_closed_oriented(out) and len(out.vertices) <= len(m.vertices)
    assert repair.is_clean(repair.check_mesh(out))
    assert out.volume == pytest.approx(m.volume, rel=0.01)
    # every vertex of the result is a vertex of the input (holes are filled from their rims)
    assert len(np.unique(np.vstack([m.vertices, out.vertices]), axis=0)) == len(m.vertices)


def test_cluster_vertices_reduces_a_surface_for_display():
    from bonepipe.render import cluster_vertices

    m = sphere(3.0, n=192)
    small = cluster_vertices(m, 0.5)
    assert 0 < len(small.faces) < len(m.faces) / 4
    f = np.asarray(small.faces)
    assert np.all((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    assert len(np.unique(np.sort(f, axis=1), axis=0)) == len(f)
    # merged vertices stay within a cell of the surface
    r = np.linalg.norm(small.vertices - m.vertices.mean(axis=0), axis=1)
    assert np.all(np.abs(r - 3.0) < 0.5 * np.sqrt(3))
    with pytest.raises(ValueError):
        cluster_vertices(m, 0.0)


def test_fill_loop_splits_a_long_polygon_and_keeps_its_orientation():
    n = 700
    t = 2 * np.pi * np.arange(n) / n
    p = np.column_stack([np.cos(t), 0.6 * np.sin(t), 0.05 * np.sin(3 * t)])
    tri = meshutil.fill_loop(p)
    assert tri.shape == (n - 2, 3)
    # every polygon edge once and every chord twice (in opposite directions): a disc
    he = np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    keys = set(map(tuple, he))
    assert len(keys) == len(he)
    boundary = [e for e in keys if (e[1], e[0]) not in keys]
    assert sorted(boundary) == sorted((i, (i + 1) % n) for i in range(n))
