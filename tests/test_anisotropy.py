"""Tests for bonepipe.morphometry.anisotropy (BoneJ-style MIL fabric tensor and degree of anisotropy).

Directions are in array-axis order: for the (z, y, x) arrays built here (1, 0, 0) is z and
(0, 0, 1) is x; for the random fields of bonepipe.randomfield.field_grid (indexed [x, y, z])
the cone axis z is array axis 2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bonepipe import randomfield as rf
from bonepipe.morphometry import anisotropy as an

Z = np.array([1.0, 0.0, 0.0])  # axis 0 of a (z, y, x) array
X = np.array([0.0, 0.0, 1.0])  # axis 2


# ---------------------------------------------------------------------------
# test structures
# ---------------------------------------------------------------------------
def plates(n=60, period=10, thickness=3, offset=5):
    """Slabs normal to axis 0: bone where (z - offset) mod period < thickness.

    With offset 5 and n = 60 each line along z starts and ends in marrow and meets
    exactly 2 interfaces per period: 12 in 60 voxels.
    """
    z = np.arange(n)
    layer = ((z - offset) % period) < thickness
    return np.broadcast_to(layer[:, None, None], (n, n, n)).copy()


def rods(n, axis, period=12.0, radius=3.0):
    """A square lattice of parallel cylinders along ``axis`` (any direction), through the cube's centre."""
    e = np.asarray(axis, dtype=float)
    e /= np.linalg.norm(e)
    u = np.cross(e, np.eye(3)[np.argmin(np.abs(e))])
    u /= np.linalg.norm(u)
    w = np.cross(e, u)
    g = np.stack(np.meshgrid(*[np.arange(n) - (n - 1) / 2.0] * 3, indexing="ij"), axis=-1)
    a = np.mod(g @ u, period) - period / 2
    b = np.mod(g @ w, period) - period / 2
    return a * a + b * b <= radius * radius


def cone_field(n, wavelength, seed, cone_half_angle_deg):
    """Eq. (1) of bonepipe.randomfield thresholded at 0 (50 % bone); wave vectors in a cone about array axis 2."""
    q, theta = rf.wave_vectors(2000, wavelength, seed, cone_half_angle_deg=cone_half_angle_deg)
    return rf.field_grid(np.zeros(3), (n, n, n), 1.0, q, theta) > 0


def golden_sphere(n):
    k = np.arange(n) + 0.5
    c = 1.0 - 2.0 * k / n
    s = np.sqrt(1.0 - c * c)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([c, s * np.cos(phi), s * np.sin(phi)], axis=1)


def isotropic_field(n, wavelength, seed, n_waves=2000):
    """A sum of cosines whose directions are a randomly rotated golden spiral (and random phases).

    Each direction is uniform on the sphere, and the set's second moment is isotropic to
    O(1 / N^2): i.i.d. directions would make the realisation anisotropic by chance
    (the spectral DA of 2000 i.i.d. directions is 0.04-0.11), which MIL rightly measures.
    """
    rng = np.random.default_rng(seed)
    q = golden_sphere(n_waves) @ Rotation.random(random_state=rng).as_matrix().T * (2.0 * math.pi / wavelength)
    theta = rng.uniform(0.0, 2.0 * math.pi, n_waves)
    return rf.field_grid(np.zeros(3), (n, n, n), 1.0, q, theta) > 0, q


def rice_da(cone_half_angle_deg):
    """DA of a thresholded Gaussian field with wave directions uniform in a double cone about z.

    Rice's formula: zero crossings per unit length along v = sqrt(v^T L v) / pi, with L the
    second moment of the wave vectors, so {MIL(v) v} is exactly the ellipsoid x^T L x = pi^2
    and DA = 1 - L_xx / L_zz, with E[cos^2] = (1 + c + c^2) / 3 on a cap of cos c.
    """
    c = math.cos(math.radians(cone_half_angle_deg))
    e_zz = (1.0 + c + c * c) / 3.0
    return 1.0 - ((1.0 - e_zz) / 2.0) / e_zz


# ---------------------------------------------------------------------------
# parallel plates
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
def test_plates_mil_along_normal_is_half_the_period(interpolation):
    # 2 interfaces per period of 10 voxels: MIL = 5 voxels, exactly; off-normal MIL = (P / 2) / cos(angle)
    dirs = [Z, [1.0, 1.0, 0.0], [1.0, 0.0, 1.0], [2.0, 1.0, 0.0]]
    out = an.mean_intercept_length(plates(), 0.02, directions=dirs, interpolation=interpolation)
    assert out["mil_mm"][0] == pytest.approx(5 * 0.02, rel=1e-12)
    assert out["intercepts"][0] == 12 * out["n_lines"][0]
    expected = 5 * 0.02 / np.abs(out["directions"] @ Z)
    np.testing.assert_allclose(out["mil_mm"][1:], expected[1:], rtol=0.02)


def test_plates_fabric_is_fully_anisotropic_with_axis_in_their_plane():
    res = an.fabric_tensor(plates(), 0.02, n_directions=96)
    # the in-plane MIL is capped by the ROI (~55 voxels) against 5 along z: DA ~ 1 - (5/55)^2
    assert res["degree_of_anisotropy"] > 0.95
    assert an.axis_angle_deg(res["main_axis"], Z) > 80.0
    # the shortest radius is the MIL along the normal, and its axis is the normal
    assert res["radii_mm"][0] == pytest.approx(5 * 0.02, rel=0.05)
    assert an.axis_angle_deg(res["eigenvectors"][:, 2], Z) < 2.0


# ---------------------------------------------------------------------------
# rods
# ---------------------------------------------------------------------------
def test_rods_along_x_give_main_axis_x():
    res = an.fabric_tensor(rods(64, X), n_directions=96)
    assert an.axis_angle_deg(res["main_axis"], X) < 5.0
    assert res["degree_of_anisotropy"] > 0.9
    # the main axis is sign-normalised: largest component positive
    assert res["main_axis"][np.argmax(np.abs(res["main_axis"]))] > 0
    np.testing.assert_allclose(np.linalg.norm(res["main_axis"]), 1.0)


@pytest.mark.parametrize("axis", [(1.0, 2.0, 3.0), (0.3, -1.0, 0.2), (0.0, 1.0, 1.0)])
def test_rotating_the_rods_moves_the_main_axis_with_them(axis):
    res = an.fabric_tensor(rods(64, axis), n_directions=96)
    assert an.axis_angle_deg(res["main_axis"], axis) < 4.0
    assert res["degree_of_anisotropy"] > 0.8


def test_nearest_sampling_reads_the_voxel_staircase():
    # BoneJ's nearest-voxel reading: lines along tilted rods cross their voxel staircase,
    # so the MIL along the rods is *shorter* than along the grid axis nearest to them
    axis = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    mask = rods(64, axis)
    near = an.mean_intercept_length(mask, directions=[axis, X], interpolation="nearest")["mil_mm"]
    lin = an.mean_intercept_length(mask, directions=[axis, X])["mil_mm"]
    assert near[0] < near[1]
    assert lin[0] > lin[1]


# ---------------------------------------------------------------------------
# random fields
# ---------------------------------------------------------------------------
def test_isotropic_field_has_low_da_and_the_rice_mil():
    mask, q = isotropic_field(96, 6.0, seed=0)
    assert abs(mask.mean() - 0.5) < 0.02
    res = an.fabric_tensor(mask, n_directions=96)
    assert res["degree_of_anisotropy"] < 0.1
    # Rice: MIL = pi / sqrt(v^T L v) = pi sqrt(3) / |q| for an isotropic spectrum (voxelisation: a few % less)
    rice = math.pi * math.sqrt(3.0) / np.linalg.norm(q[0])
    assert np.mean(res["mil"]["mil_mm"]) == pytest.approx(rice, rel=0.08)


def test_da_increases_as_the_wave_cone_narrows():
    # 90 deg = isotropic, then layers normal to z: DA follows Rice's prediction (0, 0.64, 0.86, 0.95)
    das = []
    for angle in (90.0, 60.0, 40.0, 25.0):
        res = an.fabric_tensor(cone_field(64, 8.0, 1, angle), n_directions=48)
        das.append(res["degree_of_anisotropy"])
        if angle < 90:
            assert res["degree_of_anisotropy"] == pytest.approx(rice_da(angle), abs=0.08)
            assert an.axis_angle_deg(res["main_axis"], X) > 80.0  # X here is the field's z (array axis 2)
    assert np.all(np.diff(das) > 0), das


@pytest.mark.slow
def test_default_settings_on_a_125_cube():
    # the size of a 2.5 mm cube at 0.02 mm voxels, with every default
    res = an.fabric_tensor(cone_field(125, 12.0, 2, 60.0), 0.02)
    assert res["n_directions"] == an.DEFAULT_DIRECTIONS
    assert res["degree_of_anisotropy"] == pytest.approx(rice_da(60.0), abs=0.08)
    assert an.axis_angle_deg(res["main_axis"], X) > 80.0


# ---------------------------------------------------------------------------
# units, ROI, reproducibility
# ---------------------------------------------------------------------------
def test_spacing_scales_mil_and_leaves_da_unchanged():
    mask = rods(48, (1.0, 2.0, 3.0), period=10.0, radius=2.5)
    a = an.fabric_tensor(mask, 1.0, n_directions=48, seed=3)
    b = an.fabric_tensor(mask, 0.02, n_directions=48, seed=3)
    np.testing.assert_allclose(b["mil"]["mil_mm"], 0.02 * a["mil"]["mil_mm"], rtol=1e-12)
    np.testing.assert_allclose(b["radii_mm"], 0.02 * a["radii_mm"], rtol=1e-9)
    np.testing.assert_allclose(b["tensor"], a["tensor"] / 0.02**2, rtol=1e-9)
    assert b["degree_of_anisotropy"] == pytest.approx(a["degree_of_anisotropy"], abs=1e-12)
    assert an.axis_angle_deg(a["main_axis"], b["main_axis"]) < 1e-6


@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
def test_roi_restricts_the_lines(interpolation):
    mask = plates()
    rng = np.random.default_rng(0)
    mask[30:] = rng.random(mask[30:].shape) < 0.5  # noise outside the ROI must not count
    roi = np.zeros_like(mask)
    roi[:30] = True
    out = an.mean_intercept_length(mask, directions=[Z], roi=roi, interpolation=interpolation)
    assert out["mil_mm"][0] == pytest.approx(5.0, rel=1e-12)
    assert out["line_length_mm"][0] == pytest.approx(30.0 * out["n_lines"][0], rel=1e-12)
    # a whole-array ROI is the default
    full = np.ones_like(mask)
    kw = dict(n_directions=24, interpolation=interpolation, seed=5)
    np.testing.assert_array_equal(
        an.mean_intercept_length(mask, roi=full, **kw)["mil_mm"], an.mean_intercept_length(mask, **kw)["mil_mm"]
    )


def test_sphere_roi():
    out = an.mean_intercept_length(plates(), directions=[Z, [1.0, 1.0, 0.0]], roi="sphere")
    np.testing.assert_allclose(out["mil_mm"], [5.0, 5.0 * math.sqrt(2.0)], rtol=0.03)
    # lines are cut by the ball: less line length than in the cube
    cube = an.mean_intercept_length(plates(), directions=[Z], line_spacing_vox=out["line_spacing_vox"])
    assert out["line_length_mm"][0] < cube["line_length_mm"][0]


def test_same_seed_same_result():
    mask = cone_field(48, 8.0, 4, 45.0)
    a = an.fabric_tensor(mask, 0.02, n_directions=48, seed=7)
    b = an.fabric_tensor(mask, 0.02, n_directions=48, seed=7)
    np.testing.assert_array_equal(a["mil"]["mil_mm"], b["mil"]["mil_mm"])
    np.testing.assert_array_equal(a["tensor"], b["tensor"])
    assert a["degree_of_anisotropy"] == b["degree_of_anisotropy"]
    c = an.fabric_tensor(mask, 0.02, n_directions=48, seed=8)
    assert not np.array_equal(a["mil"]["mil_mm"], c["mil"]["mil_mm"])
    assert c["degree_of_anisotropy"] == pytest.approx(a["degree_of_anisotropy"], abs=0.03)


# ---------------------------------------------------------------------------
# the ellipsoid fit and the direction set
# ---------------------------------------------------------------------------
def test_ellipsoid_fit_recovers_a_known_ellipsoid():
    rot = Rotation.from_euler("zyx", [30, -50, 110], degrees=True).as_matrix()
    radii = np.array([1.0, 2.0, 4.0])
    m = rot @ np.diag(1.0 / radii**2) @ rot.T
    dirs = an.hemisphere_directions(48)
    mil = 1.0 / np.sqrt(np.einsum("ki,ij,kj->k", dirs, m, dirs))
    res = an.ellipsoid_from_mil(dirs, mil)
    np.testing.assert_allclose(res["tensor"], m, atol=1e-12)
    np.testing.assert_allclose(res["radii_mm"], radii, rtol=1e-10)
    np.testing.assert_allclose(res["eigenvalues"], 1.0 / radii[::-1] ** 2, rtol=1e-10)
    # DA = 1 - lambda_min / lambda_max = 1 - (a / c)^2
    assert res["degree_of_anisotropy"] == pytest.approx(1.0 - (1.0 / 4.0) ** 2)
    assert an.axis_angle_deg(res["main_axis"], rot[:, 2]) < 1e-6
    assert res["positive_definite"]
    sphere = an.ellipsoid_from_mil(dirs, np.full(len(dirs), 3.0))
    assert sphere["degree_of_anisotropy"] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(sphere["radii_mm"], 3.0)


@pytest.mark.parametrize("n", [1, 24, 100, 240])
def test_cubic_direction_set(n):
    d = an.hemisphere_directions(n)
    k = 24 * math.ceil(n / 24)
    assert d.shape == (k, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert (d[:, 0] > 0).all()
    # distinct lines, none the antipode of another
    dots = np.abs(d @ d.T)
    np.fill_diagonal(dots, 0.0)
    assert dots.max() < 1.0 - 1e-9
    # closed under the cube's symmetries, so its second moment is isotropic
    np.testing.assert_allclose(d.T @ d, np.eye(3) * k / 3.0, atol=1e-9)
    if k >= 240:  # even: every orientation within 10 deg of a direction (spacing ~ 9 deg)
        probe = np.random.default_rng(0).normal(size=(4000, 3))
        probe /= np.linalg.norm(probe, axis=1)[:, None]
        assert np.degrees(np.arccos(np.abs(probe @ d.T).max(axis=1))).max() < 10.0


def test_fibonacci_direction_set():
    d = an.hemisphere_directions(100, cubic=False)
    assert d.shape == (100, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(d.T @ d, np.eye(3) * 100 / 3.0, atol=1.0)


def test_axis_angle_deg():
    assert an.axis_angle_deg([1, 0, 0], [-3, 0, 0]) == pytest.approx(0.0)
    assert an.axis_angle_deg([1, 0, 0], [0, 2, 0]) == pytest.approx(90.0)
    assert an.axis_angle_deg([1, 1, 0], [-1, 0, 0]) == pytest.approx(45.0)
    assert an.axis_angle_deg([1, 1, 0], [1, 0, 0]) == an.axis_angle_deg([1, 0, 0], [1, 1, 0])
    with pytest.raises(ValueError, match="non-zero"):
        an.axis_angle_deg([0, 0, 0], [1, 0, 0])
    with pytest.raises(ValueError, match="same length"):
        an.axis_angle_deg([1, 0], [1, 0, 0])


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------
_GOOD = plates(20, 10, 3, 5)


@pytest.mark.parametrize(
    ("mask", "kwargs", "message"),
    [
        (np.zeros((0, 4, 4), bool), {}, "empty"),
        (np.zeros((20, 20, 20), bool), {}, "no bone"),
        (np.ones((20, 20, 20), bool), {}, "no marrow"),
        (np.zeros((20, 20), bool), {}, "3-D"),
        (np.full((20, 20, 20), 2), {}, "binary"),
        (_GOOD, {"spacing_mm": 0.0}, "spacing_mm"),
        (_GOOD, {"spacing_mm": -0.02}, "spacing_mm"),
        (_GOOD, {"spacing_mm": float("nan")}, "spacing_mm"),
        (_GOOD, {"n_directions": 3}, ">= 6"),
        (_GOOD, {"line_spacing_vox": 0.0}, "line_spacing_vox"),
        (_GOOD, {"sample_step_vox": 1.5}, "sample_step_vox"),
        (_GOOD, {"interpolation": "cubic"}, "interpolation"),
        (_GOOD, {"roi": np.ones((5, 5, 5), bool)}, "roi shape"),
        (_GOOD, {"roi": np.zeros((20, 20, 20), bool)}, "roi is empty"),
        (_GOOD, {"directions": np.zeros((4, 3))}, "non-zero"),
    ],
)
def test_bad_input_raises(mask, kwargs, message):
    with pytest.raises(ValueError, match=message):
        an.fabric_tensor(mask, **kwargs)


def test_bad_ellipsoid_input_raises():
    d = an.hemisphere_directions(24)
    with pytest.raises(ValueError, match="MIL values"):
        an.ellipsoid_from_mil(d, np.ones(5))
    with pytest.raises(ValueError, match="positive"):
        an.ellipsoid_from_mil(d, np.zeros(len(d)))
    with pytest.raises(ValueError, match=">= 6"):
        an.ellipsoid_from_mil(d[:5], np.ones(5))


def test_fabric_of_mesh_cubes_follows_the_rods_and_measures_the_angle_to_the_axis():
    import trimesh

    from bonepipe.morphometry.mesh import fabric_of_cubes, fabric_summary

    # disjoint rods along z (radius 0.12 mm, 0.5 mm apart): the longest intercepts run along them
    rods = [
        trimesh.creation.cylinder(radius=0.12, height=4.0, sections=24).apply_translation([x, y, 0.0])
        for x in np.arange(-1.5, 1.6, 0.5)
        for y in np.arange(-1.5, 1.6, 0.5)
    ]
    lattice = trimesh.util.concatenate(rods)
    centre = np.zeros((1, 3))
    along = fabric_of_cubes(lattice, centre, 1.5, 0.03, np.array([[0.0, 0.0, 1.0]]))
    across = fabric_of_cubes(lattice, centre, 1.5, 0.03, np.array([[1.0, 0.0, 0.0]]))
    assert along[0]["DA"] > 0.8
    assert along[0]["angle_deg"] < 5 and across[0]["angle_deg"] > 85
    summary = fabric_summary(along + across)
    assert summary["n_cubes"] == 2 and summary["aligned_pct"] == 50.0


def test_fabric_of_plates_across_the_axis_compares_their_normal():
    import trimesh

    from bonepipe.morphometry.mesh import fabric_of_cubes

    # plates across z (0.15 mm thick, 0.5 mm apart): the shortest intercepts cross them, along z,
    # the longest lie anywhere in their plane
    plates = trimesh.util.concatenate(
        [trimesh.creation.box([4.0, 4.0, 0.15]).apply_translation([0.0, 0.0, z]) for z in np.arange(-1.75, 1.8, 0.5)]
    )
    centre, z_axis = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    (normal,) = fabric_of_cubes(plates, centre, 1.5, 0.03, z_axis, compared_axis="shortest")
    (main,) = fabric_of_cubes(plates, centre, 1.5, 0.03, z_axis)
    assert normal["angle_deg"] < 5 and main["angle_deg"] > 85
    assert np.allclose(normal["minor_axis"], main["minor_axis"]) and normal["DA"] > 0.8
    with pytest.raises(ValueError, match="compared_axis"):
        fabric_of_cubes(plates, centre, 1.5, 0.03, z_axis, compared_axis="main")


def test_a_narrower_girdle_of_waves_raises_da_with_the_struts_along_its_axis():
    da, angle = [], []
    for girdle in (90, 60, 40, 25):
        q, theta = rf.wave_vectors(1000, 0.3, 11, 0.05, None, girdle)
        solid = rf.field_grid(np.zeros(3), (72, 72, 72), 0.025, q, theta) > rf.iso_level(0.3)
        f = an.fabric_tensor(solid, 0.025, seed=0)
        da.append(f["degree_of_anisotropy"])
        angle.append(an.axis_angle_deg(f["main_axis"], [0.0, 0.0, 1.0]))
    assert all(b > a for a, b in zip(da, da[1:])), da
    assert max(angle[1:]) < 15, angle  # a girdle about z: the longest intercepts run along z
