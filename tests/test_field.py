"""Stage field (bonepipe.stages.field) and bonepipe.randomfield: Eq. (1) statistics, Eq. (2) level,
exact fast evaluation, seeds."""

import numpy as np
import pytest
import trimesh
from conftest import egg_field
from scipy.stats import norm

from bonepipe import randomfield


@pytest.fixture(scope="module")
def waves():
    return randomfield.wave_vectors(1000, 0.75, seed=randomfield.bone_seed(7, "T7"))


@pytest.fixture(scope="module")
def big_field(waves):
    q, theta = waves
    return randomfield.field_grid(np.zeros(3), (150, 150, 150), 0.2, q, theta, threads=2)


def test_mean_zero_variance_one(big_field):
    assert abs(float(big_field.mean())) < 0.02
    assert abs(float(big_field.var()) - 1.0) < 0.03


@pytest.mark.parametrize("D", [0.2, 0.35, 0.5, 0.65])
def test_fraction_above_level_matches_D(big_field, D):
    xi = randomfield.iso_level(D)
    assert xi == pytest.approx(norm.ppf(1 - D), abs=1e-12)  # Eq. (2) is the normal quantile
    assert abs(float((big_field > xi).mean()) - D) < 0.01 * D


def test_iso_level_rejects_bad_fraction():
    for bad in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError):
            randomfield.iso_level(bad)


def test_wave_vectors_shell_directions_phases():
    q, theta = randomfield.wave_vectors(20000, 0.8, seed=3)
    k = np.linalg.norm(q, axis=1)
    assert np.allclose(k, 2 * np.pi / 0.8)
    d = q / k[:, None]
    assert np.all(np.abs(d.mean(axis=0)) < 0.02)  # uniform on the sphere: zero mean direction
    assert np.allclose((d**2).mean(axis=0), 1 / 3, atol=0.01)
    assert theta.min() > 0 and theta.max() <= 2 * np.pi


def test_cone_and_spectral_width():
    q, _ = randomfield.wave_vectors(5000, 0.8, seed=3, spectral_width=0.15, cone_half_angle_deg=45)
    k = np.linalg.norm(q, axis=1)
    cos_polar = np.abs(q[:, 2]) / k
    assert cos_polar.min() >= np.cos(np.radians(45)) - 1e-12
    assert np.std(k) / np.mean(k) == pytest.approx(0.15, rel=0.1)


def test_nufft_matches_direct_sum(waves):
    q, theta = waves
    origin = np.array([-3.3, 1.7, 12.1])
    shape = (23, 19, 17)
    fast = randomfield.field_grid(origin, shape, 0.2, q, theta, block=8)
    slow = randomfield.field_grid_direct(origin, shape, 0.2, q, theta)
    assert np.max(np.abs(fast - slow)) < 1e-4
    pts = origin + 0.2 * np.array([[0, 0, 0], [22, 18, 16], [5, 9, 3]])
    direct = randomfield.field_direct(pts, q, theta)
    assert np.allclose(direct, fast[(0, 22, 5), (0, 18, 9), (0, 16, 3)], atol=1e-5)


def test_gradient_matches_finite_difference(waves):
    q, theta = waves
    fg = randomfield.field_and_gradient_block(np.zeros(3), (12, 12, 12), 0.01, q, theta)
    fd = (fg[0, 7, 5, 5] - fg[0, 5, 5, 5]) / 0.02
    assert fg[1, 6, 5, 5] == pytest.approx(fd, rel=2e-3, abs=2e-3)


def test_block_and_gradient_match_the_direct_sums_at_the_thinning_grid(waves):
    # the blocks' NUFFT (upsampling 1.25) against Eq. (1) and its analytic gradient, summed
    # directly: within float32 round-off of the values (|G| up to about 4, |grad G| about 40)
    q, theta = waves
    origin, shape, h = np.array([4.1, -2.3, 7.7]), (21, 17, 13), 0.07
    fg = randomfield.field_and_gradient_block(origin, shape, h, q, theta)
    axes = [origin[d] + h * np.arange(shape[d]) for d in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    phase = pts @ q.T + theta
    scale = np.sqrt(2.0 / len(q))
    G = scale * np.cos(phase).sum(axis=1)
    grad = -scale * np.sin(phase) @ q
    assert np.max(np.abs(fg[0].ravel() - G)) < 1e-6
    assert np.max(np.abs(fg[1:].reshape(3, -1).T - grad)) < 1e-5


def test_restricted_evaluation_is_identical_where_active(waves):
    q, theta = waves
    shape = (60, 50, 40)
    active = np.zeros(shape, bool)
    active[5:20, 5:15, 3:9] = True
    full = randomfield.field_grid(np.zeros(3), shape, 0.2, q, theta, block=16)
    part = randomfield.field_grid(np.zeros(3), shape, 0.2, q, theta, active=active, block=16)
    assert np.array_equal(full[active], part[active])
    assert (part == randomfield.OUTSIDE_VALUE).mean() > 0.5


def test_undersampled_grid_rejected(waves):
    q, theta = waves
    with pytest.raises(ValueError, match="undersamples"):
        randomfield.field_grid(np.zeros(3), (4, 4, 4), 0.5, q, theta)


def test_seeds_reproducible_and_independent():
    assert randomfield.bone_seed(1, "T7") == randomfield.bone_seed(1, "T7")
    assert randomfield.bone_seed(1, "T7") != randomfield.bone_seed(1, "T8")
    assert randomfield.bone_seed(1, "T7") != randomfield.bone_seed(2, "T7")
    waves = randomfield.wave_vectors(200, 0.75, randomfield.bone_seed(1, "x"))
    a = randomfield.field_grid(np.zeros(3), (30, 30, 30), 0.2, *waves, block=16, threads=2)
    b = randomfield.field_grid(np.zeros(3), (30, 30, 30), 0.2, *waves, block=16, threads=1)
    assert np.array_equal(a, b)  # bit-identical, whatever the thread count


def test_generate_field_restricts_to_bone(egg_bone):
    _, inner, _, _ = egg_bone
    f = egg_field(inner, global_seed=5, n_waves=300, spectral_width=0.0)
    assert f["G"].dtype == np.float32
    assert 0.1 < f["evaluated_fraction"] < 1.0
    lo = np.asarray(f["origin_mm"])
    assert np.all(lo <= inner.bounds[0] - 0.5 + 1e-9)
    hi = lo + f["spacing_mm"] * (np.array(f["G"].shape) - 1)
    assert np.all(hi >= inner.bounds[1] + 0.5 - 1e-9)
    # the bone's own seed derives from the workflow's and the bone's name; the level is Eq. (2)'s
    assert f["seed"] == randomfield.bone_seed(5, "egg")
    assert f["level"] == randomfield.iso_level(0.5)


def test_the_mask_near_a_bone_is_the_whole_grid_dilation_cut_in_slabs():
    from scipy import ndimage

    from bonepipe.mesh.rasterize import mesh_to_mask, near_surface_mask

    # a tilted torus: a curved bone whose box is mostly empty, in slabs thinner than the tube
    torus = trimesh.creation.torus(6.0, 1.5, major_sections=96, minor_sections=48)
    torus.apply_transform(trimesh.transformations.rotation_matrix(0.6, [1.0, 0.3, 0.0]))
    h, margin = 0.2, 3
    lo = torus.bounds[0] - 0.5
    shape = tuple(int(np.ceil((torus.bounds[1][d] - lo[d]) / h)) + 4 for d in range(3))
    whole = ndimage.binary_dilation(mesh_to_mask(torus, lo, shape, h), iterations=margin)
    sliced = near_surface_mask(torus, lo, shape, h, margin, slab=8)
    assert whole.any() and np.array_equal(sliced, whole)
