"""The centreline frame (bonepipe.frame) and Eq. (1) drawn in it (bonepipe.randomfield)."""

import numpy as np
import pytest

from bonepipe.frame import CentrelineFrame
from bonepipe.randomfield import (
    central_difference_weights,
    field_and_gradient_block,
    field_at_points,
    field_direct,
    field_grid,
    gradient_half_width,
    wave_vectors,
)

R_MM = 60.0  # radius of the test arc


def arc(radius=R_MM, degrees=150.0, n=200, z_pitch=0.0):
    """Points of a circular arc in the xy plane (a helix with ``z_pitch`` mm per radian)."""
    a = np.linspace(0.0, np.radians(degrees), n)
    return np.stack([radius * np.cos(a), radius * np.sin(a), z_pitch * a], axis=1)


def tube_points(n=5000, radius=R_MM, tube=5.0, seed=0, z_pitch=0.0):
    """Random points within ``tube`` mm of the test arc (away from its ends), and their angles."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.2, np.radians(140), n)
    r = tube * np.sqrt(rng.uniform(0, 1, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    ring = radius + r * np.cos(phi)
    return np.stack([ring * np.cos(a), ring * np.sin(a), z_pitch * a + r * np.sin(phi)], axis=1), a


def test_arc_length_is_the_third_coordinate():
    frame = CentrelineFrame(arc())
    x, a = tube_points()
    u = frame.local(x)
    assert abs(frame.length_mm - R_MM * np.radians(150)) < 1e-3
    np.testing.assert_allclose(u[:, 2], R_MM * a, atol=1e-4)


@pytest.mark.parametrize("pitch", [0.0, 8.0])
def test_the_map_preserves_volume_and_its_jacobian_is_its_derivative(pitch):
    # without the bend correction the volume element would be 1 - kappa p: 0.92-1.08 on this tube
    frame = CentrelineFrame(arc(z_pitch=pitch))
    x, _ = tube_points(z_pitch=pitch)
    u, J = frame.local(x, jacobian=True)
    det = np.linalg.det(J)
    assert np.abs(det - 1.0).max() < 1e-3
    numeric = np.empty_like(J)
    # a step over many samples: a twisted frame has seams of ~4e-5 mm between them (p = 5 mm)
    h = 5e-2
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        numeric[:, :, k] = (frame.local(x + step) - frame.local(x - step)) / (2 * h)
    assert np.abs(J - numeric).max() < 1e-3
    assert np.abs(np.linalg.det(numeric) - 1.0).max() < 2e-3


def test_the_map_is_continuous_across_samples():
    frame = CentrelineFrame(arc(), step_mm=0.1)
    a = np.linspace(0.5, 0.52, 5001)
    x = np.stack([(R_MM + 4) * np.cos(a), (R_MM + 4) * np.sin(a), np.full_like(a, 2.0)], axis=1)
    du = np.abs(np.diff(frame.local(x), axis=0))
    # arc steps of 0.26 um along s; no jump of more than 1e-5 mm across the cross-section
    assert du[:, :2].max() < 1e-5
    assert np.allclose(du[:, 2], du[:, 2].mean(), rtol=1e-3)


def test_frame_moves_with_the_bone():
    rng = np.random.default_rng(3)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(rotation) < 0:
        rotation[:, 0] *= -1
    shift = np.array([120.0, -40.0, 900.0])
    x, _ = tube_points(500)
    u = CentrelineFrame(arc(z_pitch=5.0)).local(x)
    moved = CentrelineFrame(arc(z_pitch=5.0) @ rotation.T + shift).local(x @ rotation.T + shift)
    np.testing.assert_allclose(moved, u, atol=1e-6)


def test_stored_frame_maps_identically(tmp_path):
    frame = CentrelineFrame(arc())
    np.savez(tmp_path / "f.npz", **frame.to_arrays())
    with np.load(tmp_path / "f.npz") as stored:
        again = CentrelineFrame.from_arrays(stored)
    x, _ = tube_points(300)
    np.testing.assert_array_equal(again.local(x), frame.local(x))


def test_straight_centreline_frame_is_a_translation():
    # the check: the warped field of a straight cylinder equals the unwarped one
    start = np.array([1.0, -2.0, -30.0])
    line = start + np.outer(np.linspace(0, 90, 40), [0, 0, 1])
    frame = CentrelineFrame(line)
    q, theta = wave_vectors(300, 0.65, 7, 0.05)
    origin, shape, h = np.array([-2.0, -4.0, 0.0]), (24, 24, 24), 0.2
    warped = field_grid(origin, shape, h, q, theta, frame=frame)
    plain = field_grid(origin, shape, h, q, np.mod(theta - q @ start, 2 * np.pi))
    # within the warped field's NUFFT tolerance (1e-4 relative at upsampling 1.25: 4.6e-4
    # measured on G of SD 1, about 5e-5 mm of surface); a wrong map would differ by the field's
    # own size
    assert np.abs(warped - plain).max() < 1e-3
    gw = field_and_gradient_block(origin, shape, h, q, theta, frame=frame)
    gp = field_and_gradient_block(origin, shape, h, q, np.mod(theta - q @ start, 2 * np.pi))
    assert np.abs(gw[0] - gp[0]).max() < 1e-3
    assert np.abs(gw[1:] - gp[1:]).max() < 1e-2  # the gradient, about 10 x G's size


def test_the_map_on_a_grid_is_the_exact_map_interpolated_from_its_lattice():
    # a rib-like bend (radius 22 mm) with a helix's twist
    frame = CentrelineFrame(arc(radius=22.0, degrees=160.0, z_pitch=2.0))
    # about the curve a radian from its start (the spline's ends bend more sharply)
    origin = np.array([22.0 * np.cos(1.0) - 1.5, 22.0 * np.sin(1.0) - 1.3, 2.0 - 1.6])
    shape, h = (30, 27, 33), 0.1
    grid = origin + h * np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)
    u, J = frame.local(grid, jacobian=True)
    ui, Ji = frame.local_on_grid(origin, shape, h, jacobian=True)
    assert 0 < np.abs(ui - u).max() < 2e-3  # mm: interpolated, within tolerance
    # the exact J steps slightly where the nearest curve sample changes (up to 0.02): the
    # interpolated one keeps det J = 1
    dJ = np.abs(Ji - J).reshape(-1, 9).max(axis=1)
    assert np.percentile(dJ, 99) < 2e-3 and dJ.max() < 0.02
    assert np.abs(np.linalg.det(Ji) - 1.0).max() < 1e-3
    # on the lattice (every 2nd point here: kappa 0.045 / mm allows 0.21 mm) it is the exact map
    np.testing.assert_allclose(ui.reshape(*shape, 3)[::2, ::2, ::2], u.reshape(*shape, 3)[::2, ::2, ::2], atol=1e-12)
    where = np.zeros(shape, bool)
    where[2:9, 5:20, 7:] = True
    np.testing.assert_array_equal(frame.local_on_grid(origin, shape, h, where=where), ui[where.ravel()])
    # a lattice no coarser than the grid, or a bend too tight for any (radius 3 mm), maps every point exactly
    np.testing.assert_array_equal(frame.local_on_grid(origin, shape, h, lattice_mm=0.1), frame.local(grid))
    tight = CentrelineFrame(arc(radius=3.0, degrees=160.0))
    o = np.array([2.0, 0.5, -0.5])
    x = o + h * np.stack(np.meshgrid(*[np.arange(10)] * 3, indexing="ij"), -1).reshape(-1, 3)
    np.testing.assert_array_equal(tight.local_on_grid(o, (10, 10, 10), h), tight.local(x))


def test_the_map_on_a_grid_reaches_past_the_centre_of_curvature_only_where_not_wanted():
    frame = CentrelineFrame(arc(radius=40.0, degrees=160.0))
    # a box from the arc across its centre of curvature (the origin)
    origin, shape, h = np.array([-1.0, -1.0, -1.0]), (440, 12, 12), 0.1
    i = np.arange(shape[0])[:, None, None]
    where = np.broadcast_to(i >= 400, shape)  # x >= 39 mm: kappa p <= 0.03
    u = frame.local_on_grid(origin, shape, h, where=where)
    x = origin + h * np.column_stack(np.nonzero(where))
    np.testing.assert_allclose(u, frame.local(x), atol=2e-3)
    with pytest.raises(ValueError, match="folds"):
        frame.local_on_grid(origin, shape, h)


def test_type3_field_matches_the_direct_sum():
    q, theta = wave_vectors(400, 0.65, 2, 0.1, girdle_half_angle_deg=30)
    x = np.random.default_rng(1).uniform(-40, 40, (3000, 3))
    g = field_at_points(x, q, theta, gradient=True)
    np.testing.assert_allclose(g[0], field_direct(x, q, theta), atol=1e-5)
    grad = -np.sqrt(2.0 / len(q)) * np.sin(x @ q.T + theta) @ q
    np.testing.assert_allclose(g[1:].T, grad, atol=1e-4)


def test_warped_gradient_is_the_derivative_of_the_warped_field():
    frame = CentrelineFrame(arc())
    q, theta = wave_vectors(300, 0.65, 4, 0.05)
    origin = np.array([R_MM * np.cos(1.0) - 1.0, R_MM * np.sin(1.0) - 1.0, -1.0])
    fg = field_and_gradient_block(origin, (12, 12, 12), 0.1, q, theta, frame=frame).astype(np.float64)
    h = 1e-3
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        plus = field_grid(origin + step, (12, 12, 12), 0.1, q, theta, frame=frame).astype(np.float64)
        minus = field_grid(origin - step, (12, 12, 12), 0.1, q, theta, frame=frame).astype(np.float64)
        assert np.abs((plus - minus) / (2 * h) - fg[1 + k]).max() < 0.05  # float32 differences
    # only the asked-for points are evaluated
    where = np.zeros((12, 12, 12), bool)
    where[3:7, 2:9, 5:] = True
    part = field_and_gradient_block(origin, (12, 12, 12), 0.1, q, theta, frame=frame, where=where)
    # (a type-3 transform's grid depends on its points: equal to its tolerance, 1e-4 relative
    # in a frame, not bit for bit; G is about 1, its gradient about 10)
    np.testing.assert_allclose(part[0, where], fg[0, where], atol=1e-3)
    np.testing.assert_allclose(part[1:, where], fg[1:, where], atol=1e-2)
    assert (part[0, ~where] < -10).all()


def test_central_differences_are_exact_on_polynomials_of_their_order():
    assert np.allclose(central_difference_weights(1), [0.5])
    assert np.allclose(central_difference_weights(2), [2 / 3, -1 / 12])
    x = np.arange(-4, 5, dtype=np.float64)
    for m in range(1, 5):
        c = central_difference_weights(m)
        for degree in range(2 * m + 1):  # d/dx x^degree at 0: 1 for degree 1, else 0
            f = (0.3 + x) ** degree  # about 0.3: every power's derivative at 0 is nonzero
            d = sum(ck * (f[4 + k] - f[4 - k]) for k, ck in enumerate(c, 1))
            assert d == pytest.approx(degree * 0.3 ** max(degree - 1, 0), abs=1e-9)
    with pytest.raises(ValueError):
        central_difference_weights(0)


def test_the_half_width_bounds_the_gradients_error_at_the_fastest_wave():
    q, _ = wave_vectors(500, 0.6, 3, 0.05)  # |q| about 10.5 rad/mm, as a rib's
    fastest = float(np.linalg.norm(q, axis=1).max())
    for spacing, tolerance in ((0.07, 3e-4), (0.05, 1e-4), (0.1, 1e-3)):
        m = gradient_half_width(q, spacing, tolerance)
        assert m is not None and 1 <= m <= 6
        # a wave of the fastest along an axis, differenced on the grid: within the tolerance, and
        # one point fewer either side is not
        x = spacing * np.arange(-m, m + 1)
        for half, within in ((m, True), (m - 1, False)):
            if half == 0:
                continue
            c = central_difference_weights(half)
            d = sum(ck * (np.sin(fastest * x[m + k]) - np.sin(fastest * x[m - k])) for k, ck in enumerate(c, 1))
            assert (abs(d / spacing / fastest - 1.0) <= tolerance) == within
    assert gradient_half_width(q, 0.3) is None  # too coarse: the exact transforms


def test_the_differenced_gradient_is_as_close_to_the_exact_map_as_the_chain_rule(monkeypatch):
    import bonepipe.randomfield as rf

    frame = CentrelineFrame(arc())
    q, theta = wave_vectors(300, 0.6, 4, 0.05)
    h, shape = 0.07, (24, 20, 22)
    origin = np.array([R_MM * np.cos(1.0) - 0.8, R_MM * np.sin(1.0) - 0.7, -0.8])
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1)
    where = np.linalg.norm(grid - np.array(shape) / 2, axis=-1) < 9  # a ball: the block partly wanted
    assert gradient_half_width(q, h) in (4, 5)  # differenced, not transformed
    fd = field_and_gradient_block(origin, shape, h, q, theta, frame=frame, where=where).astype(np.float64)
    monkeypatch.setattr(rf, "gradient_half_width", lambda *a, **k: None)
    chain = field_and_gradient_block(origin, shape, h, q, theta, frame=frame, where=where).astype(np.float64)
    # the exact map at every point, the exact gradient by the chain rule, a tight tolerance
    u, J = frame.local(origin + h * grid[where], jacobian=True)
    g = field_at_points(u, q, theta, gradient=True, eps=1e-10)
    exact = np.concatenate([g[:1], np.einsum("ip,pij->jp", g[1:], J)])
    scale = np.abs(exact[1:]).max()  # about 15 / mm
    for block in (fd, chain):
        assert np.abs(block[0, where] - exact[0]).max() < 0.02  # the lattice's 2e-3 mm at |grad G| ~ 10
        assert np.abs(block[1:, where] - exact[1:]).max() < 5e-3 * scale
    assert np.abs(fd[1:, where] - exact[1:]).max() < 1.5 * np.abs(chain[1:, where] - exact[1:]).max()
    assert (fd[0, ~where] < -10).all() and (fd[1:, ~where] == 0).all()


def test_girdle_concentrates_the_wave_vectors_across_the_axis():
    q, _ = wave_vectors(20000, 0.65, 5, girdle_half_angle_deg=20)
    z = np.abs(q[:, 2]) / np.linalg.norm(q, axis=1)
    assert z.max() <= np.sin(np.radians(20)) + 1e-12
    np.testing.assert_allclose(np.mean(z), np.sin(np.radians(20)) / 2, rtol=0.02)
    # the isotropic draw does not change with the new option's existence
    a = wave_vectors(50, 0.65, 5)
    b = wave_vectors(50, 0.65, 5, girdle_half_angle_deg=None)
    np.testing.assert_array_equal(a[0], b[0])
    with pytest.raises(ValueError, match="not both"):
        wave_vectors(50, 0.65, 5, cone_half_angle_deg=30, girdle_half_angle_deg=30)
    with pytest.raises(ValueError, match="girdle half angle"):
        wave_vectors(50, 0.65, 5, girdle_half_angle_deg=0)


def test_bad_centrelines_are_refused():
    with pytest.raises(ValueError, match="4 distinct"):
        CentrelineFrame(np.zeros((10, 3)))
    with pytest.raises(ValueError, match=r"\(M, 3\)"):
        CentrelineFrame(np.zeros((10, 2)))
    frame = CentrelineFrame(arc())
    with pytest.raises(ValueError, match="centre of curvature"):
        frame.local(np.array([[1.0, 1.0, 0.0]]))  # near the arc's centre


def test_field_stage_draws_the_field_in_the_frame_and_reports_its_jacobian():
    import trimesh

    from bonepipe.stages.field import generate_field

    # a tube bent on a 30 mm circle, its centreline the circle (an arc, ends past the tube's)
    tube = trimesh.creation.torus(major_radius=30.0, minor_radius=3.0, major_sections=96, minor_sections=24)
    frame = CentrelineFrame(arc(radius=30.0, degrees=340.0, n=300))
    settings = {
        "global_seed": 5,
        "bone": "tube",
        "n_waves": 200,
        "wavelength_mm": 1.2,
        "spectral_width": 0.05,
        "cone_half_angle_deg": None,
        "girdle_half_angle_deg": 45.0,
        "samples_per_mm": 2.5,
        "buffer_mm": 0.5,
        "volume_fraction": 0.5,
        "restrict_to_bone": True,
    }
    f = generate_field(tube, frame=frame, **settings)
    lo, hi = f["frame_jacobian_range"]
    assert 0.999 < lo <= hi < 1.001  # points near the arc's gap included
    # the stored values are Eq. (1) at the points' frame coordinates, with the phases as drawn
    q, theta = wave_vectors(200, 1.2, f["seed"], 0.05, None, 45.0)
    np.testing.assert_array_equal(f["theta"], theta)
    ijk = np.argwhere(f["G"] > -10)[::997]
    x = f["origin_mm"] + f["spacing_mm"] * ijk
    expected = field_direct(frame.local(x), q, theta)
    # to the NUFFT's tolerance in a frame (1e-4 relative: 2.7e-4 at most on a rib's blocks)
    np.testing.assert_allclose(f["G"][tuple(ijk.T)], expected, atol=1e-3)
