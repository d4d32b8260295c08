"""Stage voxelize (bonepipe.stages.voxelize) and the label volume's NIfTI file (bonepipe.io.nifti)."""

import numpy as np
import pytest
from manifold3d import Manifold

from bonepipe.io.nifti import load_labels_nifti, save_labels_nifti
from bonepipe.mesh.convert import from_manifold
from bonepipe.stages.voxelize import voxelize_bone


def sphere(r, n=96):
    return from_manifold(Manifold.sphere(r, n))


def test_labels_are_the_same_slab_by_slab(egg_assembled):
    outer, inner, m, _ = egg_assembled
    one, o1, _ = voxelize_bone(outer, inner, m["trabecular"], voxel_size_mm=0.05, slab=100_000)
    many, o2, _ = voxelize_bone(outer, inner, m["trabecular"], voxel_size_mm=0.05, slab=7)
    assert np.array_equal(o1, o2) and np.array_equal(one, many)


def test_labels_agree_with_meshes_and_affine(egg_assembled, tmp_path):
    import nibabel as nib

    outer, inner, m, _ = egg_assembled
    labels, origin, info = voxelize_bone(outer, inner, m["trabecular"], voxel_size_mm=0.05)
    vols = info["label_volumes_mm3"]
    assert vols["cortical"] == pytest.approx(m["cortical"].volume, rel=0.03)
    assert vols["trabecular"] == pytest.approx(m["trabecular"].volume, rel=0.03)
    assert vols["marrow"] == pytest.approx(m["marrow"].volume, rel=0.03)
    path = tmp_path / "labels.nii.gz"
    save_labels_nifti(labels, origin, 0.05, path)
    img = nib.load(path)
    assert np.array_equal(np.asarray(img.dataobj), labels)
    ijk = np.array([3, 4, 5, 1])
    las = origin + 0.05 * ijk[:3]
    assert np.allclose(img.affine @ ijk, [-las[0], las[1], las[2], 1])
    assert img.header.get_xyzt_units()[0] == "mm"
    # what validate reads back: the labels and the voxel size
    back, voxel_mm = load_labels_nifti(path)
    assert np.array_equal(back, labels) and voxel_mm == pytest.approx(0.05)
    assert list(tmp_path.iterdir()) == [path]  # written atomically: no partial file left


def test_validate_reads_the_sample_cubes_from_the_file_as_from_the_volume(egg_assembled, tmp_path):
    from bonepipe.morphometry.mesh import label_cube_morphometry

    outer, inner, m, _ = egg_assembled
    labels, origin, _ = voxelize_bone(outer, inner, m["trabecular"], voxel_size_mm=0.05)
    path = tmp_path / "labels.nii.gz"
    save_labels_nifti(labels, origin, 0.05, path)
    proxy, voxel_mm = load_labels_nifti(path, in_memory=False)
    assert not isinstance(proxy, np.ndarray) and proxy.shape == labels.shape
    # cubes about the middle and at a corner (shifted inside the volume)
    centres = np.array([origin + 0.05 * np.array(labels.shape) / 2, origin + 0.05 * np.array([1, 2, 3])])
    from_file = label_cube_morphometry(proxy, origin, voxel_mm, centres, 2.0)
    in_memory = label_cube_morphometry(labels, origin, voxel_mm, centres, 2.0)
    assert len(in_memory) >= 1 and from_file == in_memory


def test_the_affine_follows_the_bone_sheets_frame(tmp_path):
    import nibabel as nib

    from bonepipe.io.nifti import nifti_affine, ras_matrix

    origin, ijk = np.array([10.0, -20.0, 1200.0]), np.array([3, 4, 5, 1])
    xyz = origin + 0.1 * ijk[:3]
    # LPS (the real torso's files): x and y negated; a permuted frame: rows of the permutation
    assert np.allclose(nifti_affine(origin, 0.1, "LPS") @ ijk, [-xyz[0], -xyz[1], xyz[2], 1])
    assert np.allclose(nifti_affine(origin, 0.1, "SRA") @ ijk, [xyz[1], xyz[2], xyz[0], 1])
    assert np.allclose(nifti_affine(origin, 0.1), nifti_affine(origin, 0.1, "las"))
    path = tmp_path / "lps.nii.gz"
    save_labels_nifti(np.zeros((2, 3, 4), np.uint8), origin, 0.1, path, axes="LPS")
    assert nib.aff2axcodes(nib.load(path).affine) == ("L", "P", "S")
    for bad in ("LAX", "LLS", "LA", "RASR"):
        with pytest.raises(ValueError, match="axes must be three letters"):
            ras_matrix(bad)


def test_voxelized_sphere_volume():
    ball = sphere(3.0, 128)
    inner = sphere(2.75, 128)
    trab = sphere(1.0, 64)
    labels, origin, info = voxelize_bone(ball, inner, trab, voxel_size_mm=0.05)
    vols = info["label_volumes_mm3"]
    assert vols["trabecular"] == pytest.approx(4 / 3 * np.pi, rel=0.02)
    assert vols["cortical"] == pytest.approx(ball.volume - inner.volume, rel=0.02)
    # the summary describes the grid it returns
    assert info["shape"] == list(labels.shape) and info["origin_mm"] == origin.tolist()
    assert info["voxel_size_mm"] == 0.05
    counts = np.bincount(labels.ravel(), minlength=4)
    assert vols["marrow"] == pytest.approx(counts[3] * 0.05**3)


def test_bad_voxel_size_is_rejected():
    ball = sphere(1.0, 32)
    with pytest.raises(ValueError, match="voxel size must be positive"):
        voxelize_bone(ball, ball, ball, voxel_size_mm=0.0)


def test_compact_arrays_give_the_same_labels(egg_assembled, tmp_path):
    # what the CLI passes: the trabecular surface as float64 vertices and int32 faces from its PLY
    from bonepipe.io.mesh import load_mesh_arrays, save_mesh

    outer, inner, m, _ = egg_assembled
    save_mesh(m["trabecular"], tmp_path / "trabecular.ply")
    vertices, faces = load_mesh_arrays(tmp_path / "trabecular.ply")
    assert faces.dtype == np.int32 and np.array_equal(faces, m["trabecular"].faces)
    meshes, o1, i1 = voxelize_bone(outer, inner, m["trabecular"], voxel_size_mm=0.05, slab=9)
    arrays, o2, i2 = voxelize_bone(outer, inner, (vertices, faces), voxel_size_mm=0.05, slab=9)
    assert np.array_equal(meshes, arrays) and np.array_equal(o1, o2) and i1 == i2


def test_slabs_never_miss_a_face_by_float32_rounding():
    from bonepipe.mesh.rasterize import ZSlabs

    # z values between float32 numbers: the float32 bounds are rounded outward
    z = np.array([0.1, 0.30000000000000004, 1.0 / 3.0])
    vertices = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], z])
    slabs = ZSlabs((vertices, np.array([[0, 1, 2]], np.int32)))
    assert slabs.zmin[0] <= z.min() and slabs.zmax[0] >= z.max()
    assert slabs.piece(z.max(), z.max() + 1) is not None and slabs.piece(z.min() - 1, z.min()) is not None
    assert slabs.piece(z.max() + 1e-6, 2.0) is None


def test_a_curved_bone_is_rasterized_over_its_pieces_columns_only():
    from bonepipe.mesh.rasterize import mesh_to_mask

    # a bent tube (a quarter torus): each slab's pieces fill little of the bone's x-y box, and the
    # labels are those of each surface rasterized over the whole box
    ring = Manifold.cylinder(4.0, 20.0, 20.0, 64) - Manifold.cylinder(4.2, 14.0, 14.0, 64).translate([0, 0, -0.1])
    quarter = ring ^ Manifold.cube([30, 30, 4.0]).translate([0, 0, 0])
    outer = from_manifold(quarter.rotate([30, 0, 0]))
    inner = from_manifold((ring.scale([0.97, 0.97, 0.8]).translate([0, 0, 0.4]) ^ quarter).rotate([30, 0, 0]))
    trabecular = from_manifold(Manifold.sphere(1.0, 32).translate([12.0, 12.0, 2.0]).rotate([30, 0, 0]))
    labels, origin, info = voxelize_bone(outer, inner, trabecular, voxel_size_mm=0.25, slab=5)
    assert labels.flags.f_contiguous  # as NIfTI stores it
    want = np.zeros(labels.shape, np.uint8)
    for mesh, value in ((outer, 1), (inner, 3), (trabecular, 2)):
        want[mesh_to_mask(mesh, origin, labels.shape, 0.25)] = value
    assert np.array_equal(labels, want)
    assert info["label_volumes_mm3"]["trabecular"] == pytest.approx(4 / 3 * np.pi, rel=0.1)


def test_label_volumes_are_the_voxel_counts_times_the_voxel_volume():
    from bonepipe.stages.voxelize import LABELS, _label_volumes_mm3

    labels = np.random.default_rng(3).integers(0, 4, (23, 19, 37), dtype=np.uint8)  # 37 planes: 16 + 16 + 5
    volumes = _label_volumes_mm3(np.asfortranarray(labels), 0.1)
    for name, value in LABELS.items():
        if value:
            assert volumes[name] == np.count_nonzero(labels == value) * 0.1**3
    assert "outside" not in volumes
