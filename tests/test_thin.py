"""Stage thin (bonepipe.stages.thin) and the PyMeshLab shape diameter it uses (bonepipe.mesh.sdf)."""

import numpy as np
import pytest
from conftest import egg_field, thin_egg
from manifold3d import Manifold

from bonepipe.mesh import repair
from bonepipe.mesh.convert import from_manifold, to_manifold
from bonepipe.mesh.nearest import NearestPoints
from bonepipe.mesh.sdf import pymeshlab_shape_diameter as shape_diameter
from bonepipe.stages import thin
from bonepipe.stages.iso import extract_isosurface


def sphere(r, n=96):
    return from_manifold(Manifold.sphere(r, n))


# ---------------------------------------------------------------- rules
def test_thinning_rules():
    T = np.array([0.1, 0.2, 0.5])
    d, s = thin._thinning_displacement(T, 0.15, "above_target")
    assert np.allclose(d, [0, 0.025, 0.175]) and s is None
    d, s = thin._thinning_displacement(T, 0.15, "proportional", 0.4)
    assert np.allclose(d, 0.3 * T) and s == 0.4
    # a later pass aims at the mean: s = T* / mean T
    d, s = thin._thinning_displacement(T, 0.15, "proportional", mean_target=True)
    assert np.isclose(s, 0.15 / T.mean()) and np.allclose(d, (1 - s) * T / 2)
    with pytest.raises(ValueError):
        thin._thinning_displacement(T, 0.15, "melt")


def test_smoothing_on_mesh_is_the_one_ring_mean():
    m = sphere(1.0, 24)
    rng = np.random.default_rng(3)
    x = rng.random(len(m.vertices))
    got = thin._smooth_on_mesh(x, m, 1)
    nbrs = [[] for _ in range(len(x))]
    for a, b in m.edges_unique:
        nbrs[a].append(b)
        nbrs[b].append(a)
    want = np.array([(x[i] + x[nb].sum()) / (len(nb) + 1) for i, nb in enumerate(nbrs)])
    assert np.allclose(got, want, rtol=1e-12)


# ---------------------------------------------------------------- shape diameter
def test_shape_diameter_of_rod_is_its_diameter():
    rod = from_manifold(Manifold.cylinder(20, 1.0, 1.0, 64).refine_to_length(0.3))
    sdf = shape_diameter(rod, 120, 120)
    mid = np.abs(rod.vertices[:, 2] - 10) < 5
    # rays tilted along the axis are longer than the diameter: the SDF reads a little high
    assert 2.0 < np.median(sdf[mid]) < 2.4  # measured 2.23 (120 rays, 120 deg)


def test_shape_diameter_ignores_the_cone_as_documented():
    # PyMeshLab 2025.07 ignores cone_amplitude (bonepipe.mesh.sdf's docstring says so); if a
    # new PyMeshLab honours it, this fails and the docstring and calibration need a look
    rod = from_manifold(Manifold.cylinder(6, 0.5, 0.5, 32).refine_to_length(0.3))
    assert np.array_equal(shape_diameter(rod, 30, 60), shape_diameter(rod, 30, 150))
    with pytest.raises(ValueError):
        shape_diameter(rod, 30, 180)


def test_shape_diameter_depends_on_position_as_documented():
    # PyMeshLab 2025.07 weights each ray by 1 / (angle between the ray and the face's
    # barycentre taken as a vector from the world origin), so the same rod reads differently
    # where it sits (bonepipe.mesh.sdf's docstring says so; measured 0.87-1.12 mm for a 1 mm
    # rod). If a new PyMeshLab makes the SDF translation invariant, this fails and the thinning
    # calibration needs a look
    rod = from_manifold(Manifold.cylinder(6, 0.5, 0.5, 32).refine_to_length(0.3))
    mid = np.abs(rod.vertices[:, 2] - 3) < 1
    medians = []
    for shift in ((0, 0, 0), (0, 0, 100), (100, 0, 0)):
        moved = rod.copy()
        moved.apply_translation(shift)
        medians.append(np.median(shape_diameter(moved, 120)[mid]))
    assert max(medians) / min(medians) > 1.1
    assert all(0.7 < m < 1.3 for m in medians)


# ---------------------------------------------------------------- stage
def test_each_pass_moves_the_mean_sdf_toward_the_target(egg_bone):
    _, inner, anchor, _ = egg_bone
    target = 0.25
    _, thinned, info = thin_egg(inner, anchor, rule={"target_mm": target, "keep_fraction": 0.7, "max_passes": 4})
    passes = [p for p in info["passes"] if not p["undone"]]
    assert len(passes) >= 2
    gaps = [passes[0]["sdf_mean_before_mm"] - target] + [p["sdf_mean_mm"] - target for p in passes]
    # every pass lowers the mean SDF and comes closer to the target, without overshooting far
    assert all(b < a for a, b in zip(gaps, gaps[1:])), gaps
    assert abs(gaps[-1]) < 0.1 * target
    assert info["stopped"].startswith("mean move asked")
    # each pass's record: BV/TV falls, the network stays in one piece, every surface closed
    assert all(b["bv_tv_pct"] < a["bv_tv_pct"] for a, b in zip(passes, passes[1:]))
    assert all(p["largest_piece_fraction"] >= 0.99 and p["closed_oriented"] for p in passes)
    assert info["genus"] == passes[-1]["genus"] and thinned.is_watertight


def test_a_pass_that_breaks_the_network_is_undone(egg_bone):
    _, inner, anchor, _ = egg_bone
    # s = 0.45, then a target far below what the struts can bear: the second pass breaks them
    _, thinned, info = thin_egg(inner, anchor, rule={"target_mm": 0.1, "max_passes": 3})
    first, second = info["passes"][:2]
    assert second["undone"] and second["largest_piece_fraction"] < 0.99 and "undone" in info["stopped"]
    assert info["genus"] == first["genus"] and np.isclose(info["volume_mm3"], thinned.volume)
    with pytest.raises(ValueError):
        thin.thin_trabecular(
            thinned,
            np.zeros(len(thinned.vertices), bool),
            anchor,
            np.zeros((1, 3)),
            np.zeros(1),
            0.0,
            target_mm=0.1,
            mode="proportional",
            keep_fraction=0.5,
            rays=10,
            cone_deg=120,
            sdf_sample_mm=0.1,
            spacing_mm=0.1,
            max_passes=0,
            tolerance=0.05,
        )


def test_thinning_reduces_volume_and_stays_manifold(egg_pipeline):
    _, _, anchor, cut, thinned, info = egg_pipeline
    assert thinned.is_watertight and thinned.volume > 0
    assert repair.is_clean(repair.check_mesh(thinned))
    # struts keep ~45 % of their thickness: volume drops to roughly 0.2-0.5 of the raw cut
    assert 0.15 < thinned.volume / cut.volume < 0.6
    assert info["displacement_max_mm"] > 0
    outside = to_manifold(thinned) - to_manifold(anchor)
    # the cut follows the anchor voxelized on the 0.1 mm grid: nothing beyond it but slivers
    # thinner than a tenth of a grid cell
    assert outside.volume() < 1e-3 * thinned.volume
    if not outside.is_empty():
        assert outside.volume() / (0.5 * outside.surface_area()) < 0.01  # mean sliver thickness (mm)


def test_thinned_surface_is_float32_exact_and_measured(egg_pipeline):
    # the stage rounds the coordinates to float32 (what assemble's Booleans compute in) and
    # reports the closed surface's measures
    _, _, _, _, thinned, info = egg_pipeline
    assert np.array_equal(thinned.vertices, thinned.vertices.astype(np.float32).astype(np.float64))
    assert info["closed_oriented"] and info["repair"]["repaired"] is False
    assert info["n_faces"] == len(thinned.faces) and info["n_components"] == 1
    assert info["volume_mm3"] == pytest.approx(thinned.volume, rel=1e-9)


@pytest.fixture(scope="module")
def egg_thinning_args(egg_bone):
    """_thinned_surface's arguments for the egg: its field surface moved in by 0.02 mm, 0.1 mm grid."""
    _, inner, anchor, _ = egg_bone
    f = egg_field(inner, n_waves=200, spectral_width=0.0)
    solid = extract_isosurface(f["G"], f["origin_mm"], f["spacing_mm"], f["level"])
    d = np.full(len(solid.vertices), 0.02)
    return [(NearestPoints(solid.vertices), d, 0.0)], anchor, f["q"], f["theta"], f["level"], 0.1


def test_thinned_surface_is_the_same_slab_by_slab(egg_thinning_args):
    # slabs of 5 planes against one slab: the joined surface is the same closed surface
    args = egg_thinning_args
    one, closed_one = thin._thinned_surface(*args, slab=10_000)
    many, closed_many = thin._thinned_surface(*args, slab=5)
    assert closed_one and closed_many
    assert len(many.faces) == len(one.faces) and len(many.vertices) == len(one.vertices)
    # the field blocks differ, so its values differ within the NUFFT tolerance (1e-7)
    assert many.volume == pytest.approx(one.volume, rel=1e-6)
    assert many.area == pytest.approx(one.area, rel=1e-6)


def test_a_sloped_bone_is_joined_exactly_from_slabs_of_other_boxes():
    # a rod at 50 degrees to z: each slab of 4 planes holds another box of the grid's columns,
    # and the joined surface is the one slab's, closed (the shared planes' points bit for bit)
    import trimesh

    from bonepipe import randomfield

    rod = trimesh.creation.cylinder(radius=1.2, height=10.0, sections=48)
    rod.apply_transform(trimesh.transformations.rotation_matrix(np.radians(50), [0, 1, 0]))
    rod.apply_translation([3.0, -2.0, 5.0])
    q, theta = randomfield.wave_vectors(200, 0.75, seed=randomfield.bone_seed(3, "rod"))
    layers = [(NearestPoints(rod.vertices), np.full(len(rod.vertices), 0.02), 0.0)]
    args = (layers, rod, q, theta, randomfield.iso_level(0.3), 0.1)
    one, closed_one = thin._thinned_surface(*args, block=8, slab=10_000)
    many, closed_many = thin._thinned_surface(*args, block=8, slab=4)
    assert closed_one and closed_many
    assert len(many.faces) == len(one.faces) and len(many.vertices) == len(one.vertices)
    assert many.volume == pytest.approx(one.volume, rel=1e-6)
    # the rod spans over seven boxes of 8 cells in x, so slabs of 4 planes hold other boxes
    assert np.ptp(one.vertices[:, 0]) > 6.0


def test_depth_per_field_box_equals_the_whole_box_after_the_cap():
    # a curved tube's slab: each box's depth transformed over the box and a halo equals the
    # whole box's transform once both are capped at the halo (to float32 round-off: the
    # transform's sums run in another order on another array)
    spacing, halo, block = 0.07, 8, 16
    x, y, z = np.meshgrid(np.arange(120), np.arange(90), np.arange(30), indexing="ij")
    # a ring of radius 50 cells about (10, 45) in x-y, 9 cells thick, crossing z at a slope
    r = np.hypot(x - 10.0, y - 45.0)
    inside = np.asfortranarray((np.abs(r - 50.0 - 0.2 * z) < 9.0) & (x > 2) & (x < 117))
    cap = np.float32(halo * spacing)
    whole = thin._depth(inside, spacing, cap, halo, 30 - halo, 1)
    boxes = [
        (slice(i, min(i + block, 120)), slice(j, min(j + block, 90)))
        for i in range(0, 120, block)
        for j in range(0, 90, block)
    ]
    checked = 0
    for sl in boxes:
        if not inside[sl].any():
            continue
        c = thin._halo_crop(sl, halo, 120, 90)
        d = thin._depth(inside[c[0], c[1]], spacing, cap, halo, 30 - halo, 1)
        part = d[sl[0].start - c[0].start : sl[0].stop - c[0].start, sl[1].start - c[1].start : sl[1].stop - c[1].start]
        np.testing.assert_allclose(part, whole[sl], rtol=0, atol=2e-7)
        checked += 1
    assert checked > 10 and (whole == cap - np.float32(0.5 * spacing)).any()  # some depths were capped


def test_in_plane_points_are_the_same_from_two_boxes():
    # one plane's contour points from two boxes at other offsets: VTK's own coordinates differ
    # in the last bits, the recomputed ones are equal
    from bonepipe.mesh.contour import contour_index

    rng = np.random.default_rng(4)
    H = np.full((60, 50, 2), -1.0, np.float32, order="F")
    H[10:50, 8:44, :] = rng.uniform(-1, 1, (40, 36, 2)).astype(np.float32)
    found = []
    for xa, ya in ((0, 0), (7, 5)):
        part = np.asfortranarray(H[xa:, ya:].copy())
        p, _ = contour_index(part, 0.0)
        rows = p[:, 2] == 0
        pts = thin._in_plane_points(p[rows], part, 0.0, (xa, ya))
        found.append(pts[np.lexsort(pts.T[::-1])])
    assert len(found[0]) == len(found[1]) > 100
    assert np.array_equal(found[0], found[1])


def test_thinned_surface_is_the_same_on_more_threads(egg_thinning_args):
    # the boxes of a slab evaluated on three threads: the same surface, bit for bit
    args = egg_thinning_args
    one, _ = thin._thinned_surface(*args, block=24, slab=40)
    three, _ = thin._thinned_surface(*args, block=24, slab=40, threads=3)
    assert np.array_equal(one.faces, three.faces)
    assert np.array_equal(one.vertices, three.vertices)


@pytest.mark.slow
def test_a_moved_bone_gets_the_same_structure_moved(egg_bone):
    """Eq. (1) is drawn in the bone's frame and the SDF ignores the world: field, iso, clip,
    repair and thin of the egg moved by (200, -150, 300) mm give its thinned surface, moved."""
    from bonepipe.stages.prepare import prepare_bone

    shift = np.array([200.0, -150.0, 300.0])
    surfaces, volumes = [], []
    for move in (np.zeros(3), shift):
        outer = egg_bone[0].copy()
        outer.apply_translation(move)
        _, inner, anchor, _ = prepare_bone(outer, thickness_mm=0.25, bone="egg")
        _, out, info = thin_egg(inner, anchor, n_waves=300)
        surfaces.append(out)
        volumes.append(info["volume_mm3"])
    here, there = surfaces
    assert len(here.faces) == len(there.faces) and len(here.vertices) == len(there.vertices)
    assert np.abs(there.vertices - shift - here.vertices).max() < 1e-4
    assert volumes[1] == pytest.approx(volumes[0], rel=1e-3)


def test_thinned_surface_barely_moves_with_the_depth_capped_nearer(egg_thinning_args):
    # the anchor depth capped 0.5 mm in (the default halo) against 1.5 mm: the surface moves only
    # where the first-order distance jumps beside its zero (necks, |grad G| near 0)
    args = egg_thinning_args
    near, _ = thin._thinned_surface(*args, halo_mm=0.5)
    deep, _ = thin._thinned_surface(*args, halo_mm=1.5)
    assert np.array_equal(near.faces, deep.faces)
    assert np.abs(near.vertices - deep.vertices).max() < 0.01
    assert near.volume == pytest.approx(deep.volume, rel=1e-4)


def test_a_bv_tv_target_is_met_within_one_point(egg_bone):
    from manifold3d import OpType

    _, inner, anchor, _ = egg_bone
    scales = []
    for target_pct in (12.0, 30.0):
        _, thinned, info = thin_egg(inner, anchor, {"bv_tv_target_pct": target_pct, "inner": inner})
        inside = Manifold.batch_boolean([to_manifold(thinned), to_manifold(inner)], OpType.Intersect)
        bv_tv = 100.0 * inside.volume() / to_manifold(inner).volume()
        assert abs(bv_tv - target_pct) < 0.6, (target_pct, bv_tv)
        assert info["bv_tv_target"]["target_pct"] == target_pct
        assert abs(info["bv_tv_target"]["reached_pct"] - target_pct) < 0.3
        scales.append(info["bv_tv_target"]["move_scale"])
    assert scales[0] > 1 > scales[1]  # the rule's move (s = 0.45) gives between the two
    with pytest.raises(ValueError, match="BV/TV target"):
        thin_egg(inner, anchor, {"bv_tv_target_pct": 20.0, "inner": None})


@pytest.mark.parametrize("preset", ["osteopenic", "osteoporotic"])
def test_each_preset_lands_its_own_bv_tv_within_one_point(egg_bone, preset):
    import yaml
    from conftest import ROOT
    from manifold3d import OpType

    vertebra = yaml.safe_load((ROOT / "config" / "presets" / f"{preset}.yaml").read_text())["bone_types"]["vertebra"]
    _, inner, anchor, _ = egg_bone
    target_pct = vertebra["bv_tv_target_pct"]
    # the preset's own field (its wavelength), its target, the default thinning grid
    _, thinned, info = thin_egg(
        inner,
        anchor,
        {"bv_tv_target_pct": target_pct, "inner": inner, "spacing_mm": 0.07},
        wavelength_mm=vertebra["wavelength_mm"],
    )
    inside = Manifold.batch_boolean([to_manifold(thinned), to_manifold(inner)], OpType.Intersect)
    bv_tv = 100.0 * inside.volume() / to_manifold(inner).volume()
    assert abs(bv_tv - target_pct) < 1.0, (preset, target_pct, bv_tv)
    assert thinned.is_watertight and info["closed_oriented"]
