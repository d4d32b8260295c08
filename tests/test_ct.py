"""The CT pilot: phantom export from the exact meshes, and XCIST scans of analytic phantoms."""

import numpy as np
import pytest
import trimesh

from bonepipe.ct.image import disk_mask, roi_stats, wire_mtf
from bonepipe.ct.phantom import (
    COMPARTMENTS,
    body_fractions,
    compartment_fractions,
    read_xcist_phantom,
    rod_fractions,
    write_xcist_phantom,
)
from bonepipe.mesh.rasterize import ZSlabs, slab_volume_mm3

BONE = "ICRU_skeleton_cortical_bone_adult"


@pytest.fixture(scope="module")
def nested():
    """A spherical shell (outer r 5, inner r 4) with an off-centre trabecular ball (r 2) in its marrow."""
    outer = trimesh.creation.icosphere(5, radius=5.0)
    inner = trimesh.creation.icosphere(5, radius=4.0)
    trabecular = trimesh.creation.icosphere(4, radius=2.0)
    trabecular.apply_translation([0.5, -0.3, 0.2])
    return outer, inner, trabecular


def test_slab_volume_is_exact(nested):
    outer = nested[0]
    manifold3d = pytest.importorskip("manifold3d")
    solid = manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(outer.vertices, np.float32), tri_verts=np.asarray(outer.faces, np.uint32)
        )
    )
    box = manifold3d.Manifold.cube([20, 20, 7]).translate([-10, -10, -3])
    assert slab_volume_mm3(ZSlabs(outer), -3.0, 4.0) == pytest.approx((solid ^ box).volume(), rel=1e-6)
    assert slab_volume_mm3(ZSlabs(outer), -9.0, 9.0) == pytest.approx(outer.volume, rel=1e-12)
    with pytest.raises(ValueError, match="z_lo < z_hi"):
        slab_volume_mm3(ZSlabs(outer), 1.0, 1.0)


def test_fractions_sum_to_one_and_match_the_mesh_volumes(nested):
    outer, inner, trabecular = nested
    voxel, z0, z1 = 0.1, -1.0, 1.0
    lo = np.array([-5.3, -5.3, z0])
    fr = compartment_fractions(
        outer,
        inner,
        trabecular,
        lo_mm=lo,
        shape=(106, 106, 20),
        voxel_size_mm=voxel,
        body_centre_xy_mm=(0.0, 0.0),
        body_radius_mm=5.2,
        supersample=4,
    )
    assert set(fr) == set(COMPARTMENTS)
    total = sum(fr.values())
    assert np.abs(total - 1).max() < 1e-6
    assert min(f.min() for f in fr.values()) >= 0
    # partial volume: the shell's wall voxels hold fractions strictly between 0 and 1
    assert ((fr["cortical"] > 0.05) & (fr["cortical"] < 0.95)).sum() > 1000

    def v(m):
        return slab_volume_mm3(ZSlabs(m), z0, z1)

    vox = voxel**3
    assert fr["trabecular"].sum() * vox == pytest.approx(v(trabecular), rel=0.005)
    assert fr["marrow"].sum() * vox == pytest.approx(v(inner) - v(trabecular), rel=0.005)
    assert fr["cortical"].sum() * vox == pytest.approx(v(outer) - v(inner), rel=0.005)


def test_body_fractions_leave_the_hole_to_the_fine_grid():
    fr = body_fractions(
        lo_mm=(-10, -10, 0),
        shape=(40, 40, 2),
        voxel_size_mm=0.5,
        body_centre_xy_mm=(0, 0),
        body_radius_mm=8.0,
        holes=[((18, 18, 0), (22, 22, 2))],
    )
    hole = np.zeros((40, 40, 2))
    hole[18:22, 18:22, :] = 1
    assert np.abs(fr["soft_tissue"] + fr["air"] + hole - 1).max() < 1e-6
    assert (fr["soft_tissue"].sum() + 16 * 2) * 0.125 == pytest.approx(np.pi * 64 * 1.0, rel=0.01)


def test_the_progress_log_does_not_log_again_from_a_failing_handler():
    import contextlib
    import io
    import logging

    from bonepipe.ct.xcist import _ProgressLog

    gone = io.StringIO()
    gone.close()  # as a test's captured stderr after the test
    logger, handler = logging.getLogger("bonepipe"), logging.StreamHandler(gone)
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    bar = _ProgressLog("xcist", every_s=0.0)
    try:
        # the handler fails; logging prints its traceback (with "%s" in it) to stderr, the bar
        with contextlib.redirect_stderr(bar):
            assert bar.write(" 50%|#####     | 5/10\r") == len(" 50%|#####     | 5/10\r")
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


def test_xcist_phantom_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    a = rng.random((5, 4, 3)).astype(np.float32)
    b = rng.random((2, 3, 4)).astype(np.float32)
    vp = write_xcist_phantom(
        tmp_path / "p.json",
        [
            dict(name="a", material="water", fractions=a, lo_mm=(-1.0, -2.0, -0.3), voxel_size_mm=0.5),
            dict(name="b", material=BONE, fractions=b, lo_mm=(0.0, 0.0, 0.0), voxel_size_mm=(0.1, 0.1, 0.2)),
        ],
        isocentre_mm=(0.5, 0.5, 0.0),
    )
    # XCIST's convention: the isocentre's 1-based index coordinate
    assert vp["x_offset"][0] == pytest.approx(1.5 / 0.5 + 0.5)
    back = read_xcist_phantom(tmp_path / "p.json")
    assert [v["material"] for v in back] == ["water", BONE]
    np.testing.assert_array_equal(back[0]["fractions"], a)
    np.testing.assert_array_equal(back[1]["fractions"], b)
    np.testing.assert_allclose(back[0]["lo_mm"], [-1.5, -2.5, -0.3])
    np.testing.assert_allclose(back[1]["voxel_size_mm"], [0.1, 0.1, 0.2])
    with pytest.raises(ValueError, match="outside"):
        write_xcist_phantom(
            tmp_path / "q.json",
            [dict(name="c", material="water", fractions=a + 1, lo_mm=(0, 0, 0), voxel_size_mm=1)],
            (0, 0, 0),
        )


# --- XCIST scans (slow): a water cylinder with a cortical-bone insert and a marker at +y


def _cylinder_phantom(path, voxel=0.5, n=280, slices=6):
    c = -n * voxel / 2 + voxel * (np.arange(n) + 0.5)
    x, y = np.meshgrid(c, c, indexing="ij")

    def disk(cx, cy, r):
        return ((x - cx) ** 2 + (y - cy) ** 2 <= r * r).astype(np.float32)

    bone = disk(30, 0, 10) + disk(0, 40, 5)
    water = disk(0, 0, 60) - bone
    lo = (-n * voxel / 2, -n * voxel / 2, -slices * voxel / 2)
    vols = [
        dict(name=name, material=mat, fractions=np.repeat(f[:, :, None], slices, axis=2), lo_mm=lo, voxel_size_mm=voxel)
        for name, mat, f in (("water", "water", water), ("bone", BONE, bone))
    ]
    write_xcist_phantom(path, vols, (0.0, 0.0, 0.0))


PROTOCOL = dict(
    kvp=120,
    mA=200.0,
    rotation_s=1.0,
    views=300,
    collimation_mm=1.2,
    scan_fov_mm=180.0,
    focal_spot_mm=0.5,
    effective_kev=70.0,
)


@pytest.fixture(scope="module")
def cylinder(tmp_path_factory):
    pytest.importorskip("gecatsim")
    path = tmp_path_factory.mktemp("xcist") / "cylinder.json"
    _cylinder_phantom(path)
    return path


def _scan(cylinder, tmp, system, seed=3, **protocol):
    from bonepipe.ct import xcist

    prep, ct = xcist.simulate_scan(
        cylinder, system=system, protocol={**PROTOCOL, **protocol}, workdir=tmp, seed=seed, threads=2
    )
    fov, size = 140.0, 280
    img = xcist.reconstruct(
        ct, kernel="standard", fov_mm=fov, image_size=size, slice_mm=0.6, slices=1, effective_kev=70.0
    )
    spacing, first = xcist.image_grid(fov, size, 0.6, 1)

    def roi(cx, cy, r, minus=None):
        mask = disk_mask(img.shape, spacing, first, (cx, cy), r)
        return roi_stats(img if minus is None else img - minus.image, mask)

    roi.image = img
    return prep, roi


@pytest.mark.slow
def test_xcist_water_bone_orientation_and_noise(cylinder, tmp_path):
    from bonepipe.ct import xcist

    eid = dict(detector="EID", pixel_mm=0.6)
    prep, roi = _scan(cylinder, tmp_path / "a", eid)
    water = roi(0, -20, 10)
    assert abs(water["mean"]) < 10  # water at 0 +- 10 HU in the centre
    bone = roi(30, 0, 6)["mean"]
    predicted = 1000 * (xcist.material_mu_per_mm(BONE, 70) / xcist.water_mu_per_mm(70) - 1)
    assert bone == pytest.approx(predicted, rel=0.05)
    # the marker at +y is found at +y, and nothing at -x or -y
    assert roi(0, 40, 3)["mean"] > 1000 and abs(roi(0, -40, 3)["mean"]) < 50 and abs(roi(-30, 0, 6)["mean"]) < 50
    # the same seed gives the same scan
    again, _ = _scan(cylinder, tmp_path / "b", eid)
    np.testing.assert_array_equal(prep, again)
    # noise falls as 1 / sqrt(dose): four times the mAs, half the standard deviation; the noise is
    # measured on the difference of two seeds' images (the view-sampling streaks, the same in both, cancel)
    _, other = _scan(cylinder, tmp_path / "c", eid, seed=4)
    _, roi4 = _scan(cylinder, tmp_path / "d", eid, mA=800.0)
    _, other4 = _scan(cylinder, tmp_path / "e", eid, seed=4, mA=800.0)
    ratio = roi(0, -20, 10, minus=other)["std"] / roi4(0, -20, 10, minus=other4)["std"]
    assert ratio == pytest.approx(2.0, rel=0.10)


def _wire_phantom(path, wire_at=(3.0, 0.0), wire_mm=0.05):
    """A 40 mm water cylinder (0.25 mm grid) with a thin tungsten wire along z on a 0.01 mm grid.

    The wire's grid is off the isocentre in x only (XCIST places a grid off-centre in y mirrored).
    """
    coarse, n, slices = 0.25, 200, 4
    lo = np.array([-25.0, -25.0, -0.5])
    hole_lo = np.array([(wire_at[0] - 0.5 + 25) / coarse, (wire_at[1] - 0.5 + 25) / coarse, 0]).astype(int)
    hole_hi = hole_lo + [4, 4, slices]
    body = body_fractions(
        lo_mm=lo,
        shape=(n, n, slices),
        voxel_size_mm=coarse,
        body_centre_xy_mm=(0, 0),
        body_radius_mm=20.0,
        holes=[(hole_lo, hole_hi)],
    )
    fine_lo = lo + hole_lo * coarse
    wire = rod_fractions(
        lo_mm=fine_lo, shape=(100, 100, 100), voxel_size_mm=0.01, centre_xy_mm=wire_at, diameter_mm=wire_mm
    )
    vols = [
        dict(name="water", material="water", fractions=body["soft_tissue"], lo_mm=lo, voxel_size_mm=coarse),
        dict(name="water_fine", material="water", fractions=1 - wire, lo_mm=fine_lo, voxel_size_mm=0.01),
        dict(name="wire", material="W", fractions=wire, lo_mm=fine_lo, voxel_size_mm=0.01),
    ]
    write_xcist_phantom(path, vols, (0.0, 0.0, 0.0))


@pytest.mark.slow
def test_pcd_uhr_resolves_finer_than_eid(tmp_path):
    pytest.importorskip("gecatsim")
    from bonepipe.ct import xcist

    _wire_phantom(tmp_path / "wire.json")
    protocol = {
        **PROTOCOL,
        "views": 600,
        "scan_fov_mm": 60.0,
        "collimation_mm": 0.4,
        "quantum_noise": False,
        "electronic_noise": False,
    }
    fov, size = 8.0, 200
    out = {}
    for name, system in (
        ("EID", dict(detector="EID", pixel_mm=0.6)),
        ("PCD_UHR", dict(detector="PCD", pixel_mm=0.2, thresholds_kev=[20, 65])),
    ):
        _, ct = xcist.simulate_scan(
            tmp_path / "wire.json", system=system, protocol=protocol, workdir=tmp_path / name, seed=1
        )
        img = xcist.reconstruct(
            ct,
            kernel="R-L",
            fov_mm=fov,
            image_size=size,
            slice_mm=0.2,
            slices=1,
            effective_kev=70.0,
            centre_mm=(3.0, 0.0, 0.0),
        )
        spacing, first = xcist.image_grid(fov, size, 0.2, 1)
        peak = np.unravel_index(np.argmax(img[:, :, 0]), img.shape[:2])
        assert np.allclose(first[:2] + spacing[:2] * peak, 0.0, atol=0.05)  # the wire at the image's centre
        out[name] = wire_mtf(img, spacing, first, (0.0, 0.0), half_width_mm=1.5, wire_diameter_mm=0.05)
    assert out["PCD_UHR"]["mtf10_lp_mm"] > out["EID"]["mtf10_lp_mm"]
    assert out["PCD_UHR"]["mtf50_lp_mm"] > out["EID"]["mtf50_lp_mm"]
    print({k: (round(v["mtf50_lp_mm"], 2), round(v["mtf10_lp_mm"], 2)) for k, v in out.items()})


def test_ct_phantom_stage_on_a_nested_bone(nested, tmp_path):
    from bonepipe.stages.ctphantom import export_ct_phantom

    outer, inner, trabecular = nested
    settings = dict(slab_mm=2.0, voxel_size_mm=0.1, supersample=4, body_diameter_mm=40.0, body_voxel_mm=0.5)
    info = export_ct_phantom(outer, inner, trabecular, out_json=tmp_path / "phantom.json", **settings)
    assert abs(info["trabecular_volume_error_pct"]) < 0.5
    assert info["max_fraction_sum_error"] < 1e-6
    vols = read_xcist_phantom(tmp_path / "phantom.json")
    by_name = {v["material"]: v for v in vols}
    assert "W" in by_name and "ncat_red_marrow" in by_name
    # one map per material on each grid, none empty: cortical and trabecular bone share theirs
    fine = [v for v in vols if np.all(v["voxel_size_mm"] == 0.1)]
    assert sorted(v["material"] for v in fine) == sorted([BONE, "ncat_red_marrow", "ICRU_muscle_adult"])
    assert all(v["fractions"].any() for v in vols)
    # the bone's grid is centred on the isocentre, here the marrow's centre; the wire's lies on the x axis through it
    np.testing.assert_allclose(info["isocentre_mm"], 0, atol=0.5 + 1e-9)
    bone_grid = next(v for v in vols if v["material"] == "ncat_red_marrow")
    centre = bone_grid["lo_mm"] + bone_grid["voxel_size_mm"] * np.array(bone_grid["fractions"].shape) / 2
    np.testing.assert_allclose(centre, info["isocentre_mm"], atol=1e-9)
    wire = by_name["W"]
    wire_centre = wire["lo_mm"] + wire["voxel_size_mm"] * np.array(wire["fractions"].shape) / 2
    assert wire_centre[0] > 5.0 and abs(wire_centre[1]) < 1e-9
    assert wire["fractions"].sum() * np.prod(wire["voxel_size_mm"]) == pytest.approx(np.pi * 0.025**2 * 2.0, rel=0.02)
    with pytest.raises(ValueError, match="does not contain"):
        export_ct_phantom(
            outer, inner, trabecular, out_json=tmp_path / "q.json", **{**settings, "body_diameter_mm": 12.0}
        )


def test_ct_phantom_slab_passes_through_the_deepest_marrow(tmp_path):
    """A column whose marrow is a large ball high up and a small one low down: the slab cuts the large ball,
    and its grid spans the bone's section there, not the column's box."""
    import manifold3d as m3d

    from bonepipe.ct.phantom import deepest_point
    from bonepipe.stages.ctphantom import export_ct_phantom

    def solid(man):
        mesh = man.to_mesh()
        return trimesh.Trimesh(mesh.vert_properties[:, :3], mesh.tri_verts, process=False)

    outer = solid(
        m3d.Manifold.cube([12.0, 12.0, 16.0], center=True).translate([0, 0, 6.0])
        + m3d.Manifold.cube([30.0, 4.0, 4.0], center=True).translate([0, 0, -6.0])  # a wide bar at the bottom
    )
    inner = solid(
        m3d.Manifold.sphere(4.0, 96).translate([1.0, 0.5, 8.0]) + m3d.Manifold.sphere(1.5, 48).translate([0, 0, -6.0])
    )
    trabecular = solid(m3d.Manifold.sphere(2.0, 64).translate([1.0, 0.5, 8.0]))
    np.testing.assert_allclose(deepest_point(inner, 0.25), [1.0, 0.5, 8.0], atol=0.25)
    settings = dict(slab_mm=2.0, voxel_size_mm=0.1, supersample=2, body_diameter_mm=40.0, body_voxel_mm=0.5)
    info = export_ct_phantom(outer, inner, trabecular, out_json=tmp_path / "phantom.json", **settings)
    assert abs(info["isocentre_mm"][2] - 8.0) <= 0.5
    assert info["bone_grid"]["shape"][0] * 0.1 < 16.0  # the box's section, not the 30 mm bar below the slab
    assert abs(info["trabecular_volume_error_pct"]) < 0.5
    with pytest.raises(ValueError, match="misses the bone"):
        export_ct_phantom(outer, inner, trabecular, out_json=tmp_path / "q.json", slab_centre_z_mm=40.0, **settings)


def test_ct_morphometry_of_a_perfect_image_has_no_bias(tmp_path):
    """An 'image' that is the truth itself (bone 1500 HU, marrow 0) on a fine grid measures as the truth."""
    from bonepipe.stages.ctmorph import ct_morphometry

    inner = trimesh.creation.icosphere(4, radius=6.0)
    # a lattice of rods along x and y through the ball: a structure with thickness, separation and handles
    rods = []
    for c in np.arange(-4.03, 4.6, 2.0):
        for d in (-0.77, 0.81):
            rods.append(trimesh.creation.box([11.0, 0.8, 0.8], trimesh.transformations.translation_matrix([0, c, d])))
            rods.append(trimesh.creation.box([0.8, 11.0, 0.8], trimesh.transformations.translation_matrix([c, 0, -d])))
    trabecular = trimesh.boolean.union(rods, engine="manifold")
    trabecular = trimesh.boolean.intersection(
        [trabecular, trimesh.creation.icosphere(4, radius=5.5)], engine="manifold"
    )
    h = 0.025
    lo = np.array([-6.0, -6.0, -1.5])
    shape = (480, 480, 120)
    from bonepipe.mesh.rasterize import mesh_to_mask

    truth = mesh_to_mask(trabecular, lo + h / 2, shape, h)
    image = np.where(truth, 1500.0, 0.0).astype(np.float32)
    rows, region, panels = ct_morphometry(
        inner,
        trabecular,
        {("PERFECT", "bone"): (image, lo + h / 2, np.array([h, h, h]))},
        threshold_hu=750.0,
        analysis_voxel_mm=0.05,
        roi_mm=6.0,
        roi_margin_mm=0.5,
    )
    bias = {r["metric"]: r["bias_pct"] for r in rows}
    assert max(abs(b) for b in bias.values()) < 1.0
    assert region["bone"]["truth"]["Tb.Th_mm"] == pytest.approx(0.8, rel=0.2)
    assert panels["truth"].shape == panels["PERFECT/bone"].shape


@pytest.mark.slow
def test_xcist_slices_run_with_z(tmp_path):
    """A bone marker only above z = 0 of the phantom is in the slices above z = 0 of the image."""
    pytest.importorskip("gecatsim")
    from bonepipe.ct import xcist

    voxel, n, slices = 0.5, 200, 8
    c = -n * voxel / 2 + voxel * (np.arange(n) + 0.5)
    x, y = np.meshgrid(c, c, indexing="ij")
    bone = np.zeros((n, n, slices), np.float32)
    bone[:, :, slices // 2 :] = ((x - 20) ** 2 + y**2 <= 36)[:, :, None]
    water = np.repeat((x**2 + y**2 <= 1600).astype(np.float32)[:, :, None], slices, axis=2) - bone
    lo = (-n * voxel / 2, -n * voxel / 2, -slices * voxel / 2)
    vols = [
        dict(name="water", material="water", fractions=water, lo_mm=lo, voxel_size_mm=voxel),
        dict(name="bone", material=BONE, fractions=bone, lo_mm=lo, voxel_size_mm=voxel),
    ]
    write_xcist_phantom(tmp_path / "z.json", vols, (0.0, 0.0, 0.0))
    protocol = {**PROTOCOL, "views": 200, "collimation_mm": 3.6, "scan_fov_mm": 120.0, "quantum_noise": False}
    _, ct = xcist.simulate_scan(
        tmp_path / "z.json", system=dict(detector="EID", pixel_mm=0.6), protocol=protocol, workdir=tmp_path, seed=1
    )
    img = xcist.reconstruct(
        ct, kernel="standard", fov_mm=100.0, image_size=200, slice_mm=0.6, slices=4, effective_kev=70.0
    )
    spacing, first = xcist.image_grid(100.0, 200, 0.6, 4)
    column = img[int(round((20 - first[0]) / spacing[0])), int(round(-first[1] / spacing[1]))]
    z = first[2] + spacing[2] * np.arange(4)
    assert (column[z > 0] > 1000).all() and (column[z < 0] < 300).all(), (z, column)
