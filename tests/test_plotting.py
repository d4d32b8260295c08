"""bonepipe.plotting: the display helpers of the render and figures stages."""

import numpy as np
import pytest
from manifold3d import Manifold

from bonepipe.mesh.convert import from_manifold
from bonepipe.plotting import cluster_vertices


def test_cluster_vertices_reduces_a_surface_for_display():
    m = from_manifold(Manifold.sphere(3.0, 192))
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


def test_the_torso_figure_draws_a_bone_from_its_own_frame(tmp_path):
    import trimesh
    from PIL import Image

    from bonepipe.plotting import render_torso

    # a bone with a spur to its front left, in LAS+, and the same bone written in LPS+ (y negated,
    # winding kept outward)
    spur = trimesh.creation.box((10, 30, 10), transform=trimesh.transformations.translation_matrix((8, 15, 10)))
    las = trimesh.util.concatenate([trimesh.creation.box((20, 10, 40)), spur])
    lps = trimesh.Trimesh(las.vertices * [1.0, -1.0, 1.0], las.faces[:, ::-1], process=False)
    las.export(tmp_path / "las.ply")
    lps.export(tmp_path / "lps.ply")
    images = []
    for name, code in (("las", "LAS"), ("lps", "LPS")):
        render_torso(
            {name: str(tmp_path / f"{name}.ply")}, tmp_path / f"{name}.png", size=(200, 240), axes={name: code}
        )
        images.append(np.asarray(Image.open(tmp_path / f"{name}.png")))
    assert images[0].shape == images[1].shape and np.array_equal(images[0], images[1])
    # read as LAS, the LPS file is seen from behind: another picture
    render_torso({"lps": str(tmp_path / "lps.ply")}, tmp_path / "wrong.png", size=(200, 240))
    wrong = np.asarray(Image.open(tmp_path / "wrong.png"))
    assert not np.array_equal(images[0], wrong)


def test_cluster_vertices_takes_arrays_and_a_sparse_grid_alike():
    import trimesh

    m = from_manifold(Manifold.sphere(3.0, 96))
    v, f = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int32)
    as_mesh, as_arrays = cluster_vertices(m, 0.5), cluster_vertices((v, f), 0.5)
    assert np.array_equal(as_mesh.faces, as_arrays.faces) and np.allclose(as_mesh.vertices, as_arrays.vertices)
    # a second sphere 1 km away: the cells' grid is too large for a lookup table, and each sphere
    # is reduced as alone
    far = trimesh.Trimesh(np.vstack([v, v + 1e6]), np.vstack([f, f + len(v)]), process=False)
    apart = cluster_vertices(far, 0.5)
    assert len(apart.faces) == 2 * len(as_mesh.faces)


def test_a_display_copy_keeps_about_its_faces_on_the_surface():
    from bonepipe.plotting import display_copy

    m = from_manifold(Manifold.sphere(3.0, 400))  # about 320,000 faces
    copy = display_copy(m, 20_000)
    assert 10_000 < len(copy.faces) < 30_000
    assert np.array_equal(copy.vertices, copy.vertices.astype(np.float32))  # stored as float32
    r = np.linalg.norm(copy.vertices, axis=1)
    assert np.all(np.abs(r - 3.0) < 0.1)
    # a small surface is copied as it is
    small = from_manifold(Manifold.sphere(3.0, 24))
    assert len(display_copy(small, 20_000).faces) == len(small.faces)
    with pytest.raises(ValueError, match="max_faces"):
        display_copy(m, 0)


def test_render_writes_the_bones_display_copy(tmp_path):
    from bonepipe.io.mesh import load_mesh
    from bonepipe.stages.render import render_bone

    cortical = from_manifold(Manifold.cube((12, 12, 12), True) - Manifold.cube((10, 10, 10), True))
    trabecular = from_manifold(Manifold.sphere(4.0, 256))
    marrow = from_manifold(Manifold.cube((10, 10, 10), True) - Manifold.sphere(4.0, 256))
    render_bone(
        cortical,
        lambda: trabecular,
        lambda: marrow,
        cutaway_path=tmp_path / "cutaway.png",
        thickness_path=tmp_path / "thickness.png",
        preview_path=tmp_path / "preview.ply",
        closeup_mm=3.0,
        preview_faces=5_000,
    )
    preview = load_mesh(tmp_path / "preview.ply")
    assert 2_500 < len(preview.faces) < 7_500 < len(trabecular.faces)
    assert preview.bounds == pytest.approx(trabecular.bounds, abs=0.5)


def test_the_cutaway_draws_a_fine_surface_at_its_pixel_scale():
    import trimesh

    from bonepipe.plotting import cutaway_part, cutaway_pixel_mm, posterior_part

    cortical = trimesh.creation.box((300.0, 300.0, 300.0))
    # the camera fits the sphere about the back half of the box: radius |(300, 150, 300)| / 2
    radius = 0.5 * np.linalg.norm([300.0, 150.0, 300.0])
    assert cutaway_pixel_mm(cortical, (900, 700)) == pytest.approx(2 * radius / np.cos(np.radians(15)) / 1.4 / 700)
    fine = from_manifold(Manifold.sphere(20.0, 768))  # edges of 0.2 mm, pixels of 0.48 mm
    v, f = posterior_part(fine, 0.0)
    part_v, part_f = cutaway_part(fine, cortical)
    assert 0 < len(part_f) < len(f) / 2
    assert part_v[:, 1].max() <= 0.0  # merged vertices stay behind the cut
    cell = 0.75 * cutaway_pixel_mm(cortical)
    assert np.abs(part_v.min(axis=0) - v.min(axis=0)).max() < cell
    assert np.abs(part_v.max(axis=0) - v.max(axis=0)).max() < cell
    assert part_f.dtype == np.int32
    # faces already about a pixel across are drawn as they are
    coarse = from_manifold(Manifold.sphere(20.0, 96))
    v, f = posterior_part(coarse, 0.0)
    part_v, part_f = cutaway_part(coarse, cortical)
    assert np.array_equal(part_v, v) and np.array_equal(part_f, f)


def test_the_cutaway_keeps_the_posterior_half_in_either_frame():
    """In a frame whose +y is posterior (LPS, the BodyParts3D bones) the cut-away keeps y >= the cut,
    the mirror of what it keeps where +y is anterior (LAS, the built-in torso)."""
    from bonepipe.plotting import anterior_y, posterior_part

    assert anterior_y("LAS") == 1.0 and anterior_y("lps") == -1.0 and anterior_y("RAS") == 1.0
    with pytest.raises(ValueError):
        anterior_y("LSA")
    ball = from_manifold(Manifold.sphere(10.0, 64))
    mirrored = ball.copy()
    mirrored.vertices[:, 1] *= -1.0
    las_v, las_f = posterior_part(ball, 0.0, anterior_y("LAS"))
    lps_v, lps_f = posterior_part(mirrored, 0.0, anterior_y("LPS"))
    assert las_v[:, 1].max() <= 0.0 and lps_v[:, 1].min() >= 0.0
    assert np.array_equal(las_f, lps_f) and np.array_equal(las_v * [1.0, -1.0, 1.0], lps_v)


def test_first_of_rows_is_numpys_unique_over_rows_on_both_paths():
    from bonepipe.plotting import first_of_rows

    rows = np.random.default_rng(3).integers(0, 40, (5_000, 3))
    want = np.unique(rows, axis=0, return_index=True)[1]
    assert len(want) < len(rows)  # repeated rows
    assert np.array_equal(first_of_rows(rows, 40), want)
    assert np.array_equal(first_of_rows(rows, 2**22), want)  # the two-key path
