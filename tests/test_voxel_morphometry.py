"""Tests for bonepipe.morphometry.voxel (BoneJ-compatible voxel morphometry)."""

from __future__ import annotations

import csv
import math
import time

import numpy as np
import pytest
from conftest import shared_path
from scipy import ndimage as ndi
from skimage.measure import euler_number

from bonepipe.morphometry import voxel as vm

SHAPES = ("data", "bonej-shapes")


# ---------------------------------------------------------------------------
# BoneJ's own thickness test volumes and its Java results
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bonej_results():
    """BoneJ reference means and our maps' means for the 67 oracle shapes."""
    npz = shared_path(*SHAPES, "shapes.npz")
    ref_csv = shared_path(*SHAPES, "bonej_thickness_means.csv")
    z = np.load(npz)
    with open(ref_csv) as fh:
        rows = list(csv.DictReader(fh))
    results = []
    t0 = time.perf_counter()
    for row in rows:
        name = f"{row['shape']}_{row['size_vox']}"
        shape = tuple(int(v) for v in z[name + "_shape"])
        mask = np.unpackbits(z[name], count=int(np.prod(shape))).reshape(shape).astype(bool)
        thick = vm.local_thickness(mask, 1.0)  # unmasked, voxel units
        results.append(
            {
                "shape": row["shape"],
                "size": int(row["size_vox"]),
                "bonej": float(row["bonej_mean_thickness_vox"]),
                "nonzero": float(thick[thick > 0].mean()),
                "foreground": float(thick[mask].mean()),
            }
        )
    elapsed = time.perf_counter() - t0
    print(f"\nlocal thickness of {len(results)} BoneJ shapes: {elapsed:.1f} s")
    return results


@pytest.mark.slow
def test_all_67_shapes_present(bonej_results):
    kinds = [r["shape"] for r in bonej_results]
    assert len(bonej_results) == 67
    assert kinds.count("rod") == 24 and kinds.count("sphere") == 23 and kinds.count("brick") == 20


@pytest.mark.slow
def test_thickness_means_match_bonej_java(bonej_results):
    # BoneJ's convention: unmasked map, mean over voxels > 0
    diffs = np.array([abs(r["nonzero"] - r["bonej"]) for r in bonej_results])
    worst = bonej_results[int(np.argmax(diffs))]
    print(f"\nmax |ours - BoneJ| = {diffs.max():.2e} voxel ({worst['shape']} {worst['size']})")
    for r, d in zip(bonej_results, diffs):
        assert d <= 1e-2, f"{r['shape']} {r['size']}: {r['nonzero']} vs BoneJ {r['bonej']}"
    # the reference CSV is rounded to 1e-4; we match it to that rounding
    assert diffs.max() <= 1e-3


@pytest.mark.slow
def test_foreground_mean_is_not_the_bonej_test_convention(bonej_results):
    # the mean over foreground voxels (= masked map) includes no low overshoot
    # voxels, so it is never below the voxels>0 mean and clearly above on balls
    for r in bonej_results:
        assert r["foreground"] >= r["nonzero"] - 1e-6
    balls = [r for r in bonej_results if r["shape"] == "sphere"]
    assert all(r["foreground"] - r["bonej"] > 0.1 for r in balls)


@pytest.mark.slow
def test_bonej_acceptance_bands(bonej_results):
    for r in bonej_results:
        m, s = r["nonzero"], r["size"]
        if r["shape"] == "rod":
            assert abs(m - s) <= 1.5, (s, m)
        elif r["shape"] == "sphere":
            expected = 1.9441872882 * s - 1.218936
            assert abs(m - expected) <= 0.1 * expected, (s, m, expected)
        else:
            expected = s if s % 2 == 0 else s + 1
            assert abs(m - expected) <= 0.05 * expected, (s, m, expected)


def test_thickness_stats_conventions_on_oracle_shape():
    npz = shared_path(*SHAPES, "shapes.npz")
    z = np.load(npz)
    shape = tuple(int(v) for v in z["sphere_10_shape"])
    ball = np.unpackbits(z["sphere_10"], count=int(np.prod(shape))).reshape(shape).astype(bool)
    nz = vm.thickness_stats(ball, 0.1, over="nonzero")
    fg = vm.thickness_stats(ball, 0.1)
    assert nz["mean_mm"] == pytest.approx(18.4025 * 0.1, abs=1e-4)
    assert fg["over"] == "foreground" and fg["n_voxels"] == int(ball.sum())
    masked = vm.local_thickness(ball, 0.1, mask_output=True)
    assert fg["mean_mm"] == pytest.approx(masked[ball].mean(), rel=1e-12)
    assert fg["max_mm"] == pytest.approx(masked.max(), rel=1e-12)
    assert fg["sd_mm"] == pytest.approx(masked[ball].std(), rel=1e-9)


# ---------------------------------------------------------------------------
# local thickness: properties on small hand-checkable volumes
# ---------------------------------------------------------------------------
def test_painting_keeps_the_largest_ball_over_every_voxel():
    # the compiled painter (largest ball first, each voxel once) against every ball painted by max
    rng = np.random.default_rng(7)
    shape = (23, 17, 29)
    centres = np.stack([rng.integers(0, n, 300) for n in shape], axis=1)
    rsq = rng.integers(0, 60, 300).astype(np.int32)
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1)
    want = np.zeros(shape, np.int32)
    for c, r2 in zip(centres, rsq):
        inside = ((grid - c) ** 2).sum(axis=-1) <= r2
        want[inside] = np.maximum(want[inside], r2)
    assert np.array_equal(vm._paint_spheres(shape, centres, rsq), want)


def test_single_voxel_map():
    a = np.zeros((5, 5, 5), bool)
    a[2, 2, 2] = True
    t = vm.local_thickness(a)
    # r = 1, radius^2 = 1: the ball is the voxel and its 6 face neighbours
    expected = ndi.generate_binary_structure(3, 1)
    assert np.array_equal(t > 0, np.pad(expected, 1))
    assert np.allclose(t[t > 0], 2.0)
    tm = vm.local_thickness(a, mask_output=True)
    assert tm[2, 2, 2] == 2.0 and np.count_nonzero(tm) == 1


@pytest.mark.parametrize("t", [2, 4, 6])
def test_infinite_even_slab_reads_exactly_t(t):
    # the slab spans the whole stack laterally; the border is not background
    a = np.zeros((t + 6, 12, 12), bool)
    a[3 : 3 + t] = True
    th = vm.local_thickness(a, 0.25)
    assert np.allclose(th[a], 0.25 * t)
    assert np.allclose(th[th > 0], 0.25 * t)


def test_spacing_scales_linearly_and_masking():
    rng = np.random.default_rng(3)
    f = ndi.gaussian_filter(rng.standard_normal((40, 40, 40)), 2.0)
    a = f > np.quantile(f, 0.8)
    t1 = vm.local_thickness(a, 1.0)
    t2 = vm.local_thickness(a, 0.037)
    assert np.allclose(t2, 0.037 * t1, rtol=1e-6)
    tm = vm.local_thickness(a, 1.0, mask_output=True)
    assert np.array_equal(tm[a], t1[a]) and not tm[~a].any()
    assert (t1[a] > 0).all()
    assert t1.dtype == np.float64 and t1.shape == a.shape


def test_background_padding_and_axis_permutation_invariance():
    rng = np.random.default_rng(4)
    f = ndi.gaussian_filter(rng.standard_normal((30, 34, 26)), 2.0)
    a = f > np.quantile(f, 0.8)
    a[:2] = a[-2:] = False
    a[:, :2] = a[:, -2:] = False
    a[:, :, :2] = a[:, :, -2:] = False
    t = vm.local_thickness(a)
    tp = vm.local_thickness(np.pad(a, 7))
    assert np.array_equal(tp[7:-7, 7:-7, 7:-7], t)
    assert not tp[:7].any()
    perm = vm.local_thickness(np.ascontiguousarray(a.transpose(2, 0, 1)))
    assert np.allclose(perm, t.transpose(2, 0, 1), atol=1e-5)
    flip = vm.local_thickness(np.ascontiguousarray(a[::-1, :, ::-1]))
    assert np.allclose(flip, t[::-1, :, ::-1], atol=1e-5)


def test_map_at_least_twice_local_distance_inside():
    rng = np.random.default_rng(5)
    f = ndi.gaussian_filter(rng.standard_normal((36, 36, 36)), 2.5)
    a = f > np.quantile(f, 0.85)
    a = np.pad(a, 1)
    t = vm.local_thickness(a)
    # every foreground voxel lies in some painted ball, whose diameter is at
    # least twice its own distance to background (before clean-up, which only
    # touches surface voxels)
    d = ndi.distance_transform_edt(a)
    interior = ndi.binary_erosion(a, ndi.generate_binary_structure(3, 3), border_value=0)
    interior = ndi.binary_erosion(interior, ndi.generate_binary_structure(3, 3), border_value=0)
    assert (t[interior] >= 2 * d[interior] - 1e-4).all()
    assert t.max() <= 2 * d.max() + 1e-4


@pytest.mark.slow
def test_thickness_256_cubed_timing():
    rng = np.random.default_rng(0)
    f = ndi.gaussian_filter(rng.standard_normal((256, 256, 256)).astype(np.float32), 3.0)
    a = f > np.quantile(f, 0.85)
    t0 = time.perf_counter()
    t = vm.local_thickness(a, 1.0)
    elapsed = time.perf_counter() - t0
    print(
        f"\nlocal_thickness 256^3, {100 * a.mean():.1f} % bone: {elapsed:.1f} s, mean over bone {t[a].mean():.3f} voxel"
    )
    assert (t[a] > 0).all()


# ---------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "bad",
    [
        np.ones((4, 4), bool),  # 2-D
        np.zeros((0, 3, 3), bool),  # empty
        np.full((3, 3, 3), 2, np.uint8),  # not 0/1
        np.full((3, 3, 3), np.nan),  # NaN
        np.array([[["a"]]]),  # strings
        np.zeros((4, 4, 4), bool),  # no foreground
        np.ones((4, 4, 4), bool),  # no background
    ],
)
def test_local_thickness_rejects_bad_masks(bad):
    with pytest.raises(ValueError):
        vm.local_thickness(bad)


@pytest.mark.parametrize(
    "spacing", [0, -1.0, float("nan"), float("inf"), True, "0.1", None, (0.1, 0.1, 0.1), np.array([0.1])]
)
def test_rejects_bad_spacing(spacing):
    a = np.zeros((5, 5, 5), bool)
    a[2, 2, 2] = True
    with pytest.raises(ValueError):
        vm.local_thickness(a, spacing)
    with pytest.raises(ValueError):
        vm.connectivity(a, spacing)
    roi = np.ones_like(a)
    with pytest.raises(ValueError):
        vm.voxel_morphometry(a, roi, spacing)


def test_accepts_numeric_01_masks():
    a = np.zeros((5, 5, 5), np.uint8)
    a[2, 2, 2] = 1
    assert np.array_equal(vm.local_thickness(a), vm.local_thickness(a.astype(bool)))
    assert np.array_equal(vm.local_thickness(a, np.float32(0.5)), vm.local_thickness(a, np.array(0.5)))
    assert vm.euler_characteristic(a.astype(float)) == 1


def test_other_functions_validate():
    with pytest.raises(ValueError):
        vm.euler_characteristic(np.ones((3, 3), bool))
    with pytest.raises(ValueError):
        vm.connectivity(np.ones((3, 3, 3), bool), 1.0, tv_mm3=-5)
    with pytest.raises(ValueError):
        vm.separation_stats(np.zeros((4, 4, 4), bool), np.ones((4, 4, 5), bool), 1.0)
    with pytest.raises(ValueError):
        vm.voxel_morphometry(np.zeros((4, 4, 4), bool), np.ones((4, 4, 4), bool), 1.0)
    with pytest.raises(ValueError):
        vm.thickness_stats(np.pad(np.ones((2, 2, 2), bool), 1), 1.0, over="all")


# ---------------------------------------------------------------------------
# Euler characteristic
# ---------------------------------------------------------------------------
def _ring_xy(n, z, shape, x0=0, y0=0):
    a = np.zeros(shape, bool)
    a[z, y0 : y0 + n, x0] = a[z, y0 : y0 + n, x0 + n - 1] = True
    a[z, y0, x0 : x0 + n] = a[z, y0 + n - 1, x0 : x0 + n] = True
    return a


def test_euler_oracles():
    single = np.zeros((3, 3, 3), bool)
    single[1, 1, 1] = True
    assert vm.euler_characteristic(single) == 1
    assert vm.euler_characteristic(np.ones((1, 1, 1), bool)) == 1
    hollow = np.ones((3, 3, 3), bool)
    hollow[1, 1, 1] = False
    assert vm.euler_characteristic(hollow) == 2
    torus = _ring_xy(5, 2, (5, 7, 7), 1, 1)
    assert vm.euler_characteristic(torus) == 0
    # solid torus: a thick square ring
    thick = np.zeros((6, 12, 12), bool)
    thick[1:5, 1:11, 1:11] = True
    thick[:, 4:8, 4:8] = False
    assert vm.euler_characteristic(thick) == 0
    assert vm.euler_characteristic(np.zeros((4, 4, 4), bool)) == 0


def _linked_rings(touching: bool):
    shape = (7, 7, 9)
    n = 4 if touching else 5
    a = _ring_xy(n, 2, shape)  # ring A in the plane z = 2, hole around (2, 2)
    # ring B in the plane y = 2, a square in (x, z) through A's hole
    b = np.zeros(shape, bool)
    b[0:5, 2, 2] = b[0:5, 2, 6] = True
    b[0, 2, 2:7] = b[4, 2, 2:7] = True
    assert not (a & b).any()
    return a | b


def test_linked_rings():
    # touching chain links: one object, two tunnels -> 1 - 2 = -1
    r = _linked_rings(touching=True)
    assert vm.euler_characteristic(r) == -1
    # separate links: two objects with one tunnel each -> 0
    assert vm.euler_characteristic(_linked_rings(touching=False)) == 0


@pytest.mark.parametrize("seed", range(6))
def test_euler_equals_skimage_on_random_volumes(seed):
    rng = np.random.default_rng(seed)
    shape = tuple(rng.integers(1, 24, size=3))
    p = [0.05, 0.2, 0.4, 0.5, 0.7, 0.95][seed]
    a = rng.random(shape) < p
    assert vm.euler_characteristic(a) == euler_number(a, connectivity=3)
    f = ndi.gaussian_filter(rng.standard_normal((40, 30, 35)), 1.5)
    b = f > np.quantile(f, 0.6 + 0.05 * seed)
    assert vm.euler_characteristic(b) == euler_number(b, connectivity=3)


# ---------------------------------------------------------------------------
# connectivity with BoneJ's edge correction
# ---------------------------------------------------------------------------
def _box_frame(nz, ny, nx):
    f = np.zeros((nz, ny, nx), bool)
    for a in (0, -1):
        for b in (0, -1):
            f[a, b, :] = True
            f[a, :, b] = True
            f[:, a, b] = True
    return f


def test_box_frame_bonej_conn_5():
    # BoneJ's box frame lies inside the stack, clear of its faces: then no
    # edge correction applies and Conn = 1 - chi = 5 (for the frame touching
    # the stack faces the correction would be -2 and Conn 3, see below)
    frame = np.pad(_box_frame(32, 64, 128), 1)
    r = vm.connectivity(frame, 0.5)
    assert r["euler"] == -4
    assert r["delta_euler"] == -4
    assert r["conn"] == 5
    stack_volume = frame.size * 0.5**3
    assert r["tv_mm3"] == pytest.approx(stack_volume)
    assert r["conn_density_mm-3"] == pytest.approx(5 / stack_volume)
    r2 = vm.connectivity(frame, 0.5, tv_mm3=100.0)
    assert r2["conn_density_mm-3"] == pytest.approx(0.05)


def test_frame_filling_stack_is_a_rod_lattice_cell():
    # a frame on the stack edges is one unit cell of an infinite cubic rod
    # lattice (1 node, 3 rods per cell): delta_chi = 1 - 3 = -2 per cell
    r = vm.connectivity(_box_frame(8, 9, 10))
    assert r["euler"] == -4 and r["delta_euler"] == -2 and r["conn"] == 3


def test_cube_filling_stack_delta_zero():
    r = vm.connectivity(np.ones((3, 3, 3), bool), 0.1)
    assert r["euler"] == 1 and r["delta_euler"] == 0 and r["conn"] == 1
    assert r["conn_density_mm-3"] == pytest.approx(1 / 0.027)
    one = vm.connectivity(np.ones((1, 1, 1), bool))
    assert one["delta_euler"] == 0


def _rod_lattice(n, p, lo, hi):
    c = np.arange(n * p) % p
    s = (c >= lo) & (c <= hi)
    return (
        (s[None, :, None] & s[None, None, :])
        | (s[:, None, None] & s[None, None, :])
        | (s[:, None, None] & s[None, :, None])
    )


@pytest.mark.parametrize("n", [1, 2, 3])
def test_rod_lattice_delta_chi_per_cell(n):
    # nodes inside the stack, rods cut by the faces: delta_chi = -2 n^3 exactly,
    # while the uncorrected chi is -2 n^3 + 3 n^2
    lat = _rod_lattice(n, 8, 3, 5)
    r = vm.connectivity(lat)
    assert r["euler"] == -2 * n**3 + 3 * n**2
    assert r["delta_euler"] == -2 * n**3
    # the same lattice cut through its nodes (frame-like cells)
    m = 8 * n + 1
    lat2 = _rod_lattice(n + 1, 8, 0, 0)[:m, :m, :m]
    assert vm.connectivity(lat2)["delta_euler"] == -2 * n**3


def test_delta_chi_symmetry():
    rng = np.random.default_rng(11)
    f = ndi.gaussian_filter(rng.standard_normal((30, 26, 22)), 1.5)
    a = f > np.quantile(f, 0.7)
    d0 = vm.connectivity(a)["delta_euler"]
    for b in (a.transpose(1, 2, 0), a[::-1], a[:, ::-1, ::-1], a.transpose(2, 1, 0)):
        assert vm.connectivity(np.ascontiguousarray(b))["delta_euler"] == d0


def test_purify():
    a = np.zeros((12, 12, 12), bool)
    a[1:8, 1:8, 1:8] = True
    a[3:5, 3:5, 3:5] = False  # cavity
    a[10, 10, 10] = True  # small particle
    p = vm.purify(a)
    expected = np.zeros_like(a)
    expected[1:8, 1:8, 1:8] = True
    assert np.array_equal(p, expected)
    assert vm.euler_characteristic(p) == 1


# ---------------------------------------------------------------------------
# surface area and the full set
# ---------------------------------------------------------------------------
def test_surface_area_bonej_cube():
    a = np.zeros((5, 5, 5), bool)
    a[1:4, 1:4, 1:4] = True
    assert vm.surface_area(a, 0.1) == pytest.approx(0.24, rel=1e-5)
    full = np.ones((3, 3, 3), bool)  # the surface closes at the stack faces
    assert vm.surface_area(full, 0.1) == pytest.approx(0.24, rel=1e-5)


def _plates(spacing):
    # z layout: out | bone 4 | marrow 8 | bone 4 | marrow 8 | bone 4 | out
    n = 20
    bone = np.zeros((30, n, n), bool)
    for z0 in (1, 13, 25):
        bone[z0 : z0 + 4] = True
    roi = np.zeros_like(bone)
    roi[1:29] = True
    return bone, roi, n


def test_voxel_morphometry_on_plates():
    s = 0.05
    bone, roi, n = _plates(s)
    r = vm.voxel_morphometry(bone, roi, s)
    assert r["voxel_size_mm"] == s
    assert r["TV_mm3"] == pytest.approx(28 * n * n * s**3)
    assert r["BV/TV"] == pytest.approx(12 / 28)
    assert r["BV/TV_%"] == pytest.approx(1200 / 28)
    # each plate meshes to a closed box through the boundary voxel centres
    bs = 3 * (2 * (n - 1) ** 2 + 4 * 3 * (n - 1)) * s * s
    assert r["BS_mm2"] == pytest.approx(bs, rel=1e-5)
    assert r["BS/TV_mm-1"] == pytest.approx(bs / r["TV_mm3"], rel=1e-5)
    assert r["BS/BV_mm-1"] == pytest.approx(bs / r["BV_mm3"], rel=1e-5)
    assert r["Tb.Th_mm"] == pytest.approx(4 * s, rel=1e-6)
    assert r["Tb.Th.SD_mm"] == pytest.approx(0, abs=1e-6)
    assert r["Tb.Th.Max_mm"] == pytest.approx(4 * s, rel=1e-6)
    assert r["Tb.Sp_mm"] == pytest.approx(8 * s, rel=1e-6)
    assert r["Tb.Sp.Max_mm"] == pytest.approx(8 * s, rel=1e-6)
    assert r["Tb.N_mm-1"] == pytest.approx((12 / 28) / (4 * s))
    assert r["Tb.N.1/(Th+Sp)_mm-1"] == pytest.approx(1 / (12 * s))
    sp = vm.separation_stats(bone, roi, s)
    assert sp["mean_mm"] == pytest.approx(r["Tb.Sp_mm"])
    for key in ("BS_method", "Tb.N_method", "Conn_method", "Thickness_method"):
        assert isinstance(r[key], str)


def test_voxel_morphometry_conn_density_on_rod_lattice():
    s = 0.1
    n = 3
    bone = _rod_lattice(n, 8, 3, 5)
    noise = np.zeros_like(bone)
    noise[0, 0, 0] = True  # a stray particle, removed by purify
    roi = np.ones_like(bone)
    r = vm.voxel_morphometry(bone | noise, roi, s)
    tv = bone.size * s**3
    assert r["Conn"] == 1 + 2 * n**3
    assert r["Conn.D_mm-3"] == pytest.approx((1 + 2 * n**3) / tv)
    assert r["Tb.Th_mm"] == pytest.approx(vm.thickness_stats(bone | noise, s)["mean_mm"])


def test_voxel_morphometry_in_ranges_for_trabecular_like_volume():
    rng = np.random.default_rng(2)
    f = ndi.gaussian_filter(rng.standard_normal((96, 96, 96)), 2.5)
    bone = f > np.quantile(f, 0.85)
    roi = np.ones_like(bone)
    r = vm.voxel_morphometry(bone, roi, 0.04)
    assert r["BV/TV"] == pytest.approx(0.15, abs=1e-3)
    assert 0 < r["Tb.Th_mm"] < r["Tb.Sp_mm"]
    assert r["Tb.Th.Max_mm"] >= r["Tb.Th_mm"] and r["Tb.Sp.Max_mm"] >= r["Tb.Sp_mm"]
    # plate model: BS/BV = 2 / Tb.Th for ideal plates; rods and edges make it larger
    assert r["BS/BV_mm-1"] > 1.5 / r["Tb.Th_mm"]
    assert math.isfinite(r["Conn.D_mm-3"]) and r["Conn"] > 1
