"""Stage calibrate (bonepipe.stages.calibrate) and the cube of bone it builds (bonepipe.pipeline)."""

from functools import partial

import numpy as np
import pytest

from bonepipe.pipeline import cube_bone_metrics
from bonepipe.stages.calibrate import LENGTH_POWER, _distance_to_centre, _scaled, calibrate_bone_types

FIELD = {"samples_per_mm": 5.0, "buffer_mm": 0.5, "n_waves": 300, "restrict_to_bone": True}
THIN = {
    "mode": "proportional",
    "sdf_rays": 20,
    "sdf_cone_deg": 120.0,
    "sdf_sample_mm": 0.1,
    "spacing_mm": 0.1,
    "max_passes": 1,
    "tolerance": 0.05,
}
STRUCTURE = {
    "spectral_width": 0.15,
    "cone_half_angle_deg": None,
    "volume_fraction": 0.5,
    "keep_fraction": 0.45,
    "thickness_target_mm": 0.15,
}
# the grid of one candidate: STRUCTURE
AXES = {
    "spectral_widths": [STRUCTURE["spectral_width"]],
    "cone_half_angles_deg": [STRUCTURE["cone_half_angle_deg"]],
    "volume_fractions": [STRUCTURE["volume_fraction"]],
    "keep_fractions": [STRUCTURE["keep_fraction"]],
}
BUILD = partial(
    cube_bone_metrics,
    bone_mm=4.0,
    measure_mm=1.5,
    voxel_mm=0.04,
    margin_mm=0.4,
    cortical_thickness_mm=0.25,
    clip_band_min_faces=12_000_000,
    field=FIELD,
    thin=THIN,
    seed=7,
)
RANGES = {
    "vertebra": {
        "BV/TV": (8, 27),
        "BS/TV": (1.6, 4.5),
        "Conn.D": (2, 5),
        "BS/BV": (12, 28),
        "Tb.Th": (0.10, 0.17),
        "Tb.Sp": (0.66, 1.0),
    }
}


def test_scaling_follows_the_lengths():
    m = {"BV/TV": 15.0, "BS/TV": 3.0, "BS/BV": 20.0, "Conn.D": 4.0, "Tb.Th": 0.2, "Tb.Sp": 0.8}
    s = _scaled(m, 2.0)
    assert s == {"BV/TV": 15.0, "BS/TV": 1.5, "BS/BV": 10.0, "Conn.D": 0.5, "Tb.Th": 0.4, "Tb.Sp": 1.6}
    assert set(LENGTH_POWER) == set(m)


def test_distance_counts_misses_then_the_worst_metric_and_a_high_conn_d_is_tunable():
    r = RANGES["vertebra"]
    centre = {k: 0.5 * (lo + hi) for k, (lo, hi) in r.items()}
    assert _distance_to_centre(centre, r) == (0, 0.0, 0.0)
    assert _distance_to_centre(centre | {"Conn.D": 9.0}, r) == (0, 0.0, 0.0)
    z = 5.5 / 1.5
    assert _distance_to_centre(centre | {"Conn.D": 9.0}, r, tunable=False) == pytest.approx((1, z, z**2))
    # one metric at an edge ranks behind two halfway to theirs
    at_edge = centre | {"Tb.Th": 0.17}
    halfway = centre | {"Tb.Th": 0.135 + 0.5 * 0.035, "Tb.Sp": 0.83 + 0.5 * 0.17}
    assert _distance_to_centre(halfway, r) < _distance_to_centre(at_edge, r)
    assert _distance_to_centre(halfway, r) == pytest.approx((0, 0.5, 0.5))


def calibrate(build=BUILD, axes=AXES, refinements=1, refined_candidates=1):
    """calibrate_bone_types on RANGES with the tests' fixed settings."""
    return calibrate_bone_types(
        RANGES,
        axes=axes,
        thickness_target_mm=0.15,
        reference_wavelength_mm=0.7,
        refinements=refinements,
        refined_candidates=refined_candidates,
        samples_per_mm=5.0,
        build=build,
    )


@pytest.fixture(scope="module")
def calibrated():
    return calibrate()


def test_calibration_picks_the_wavelength_the_scaling_predicts(calibrated):
    per_type, grid = calibrated
    r = per_type["vertebra"]
    m0 = grid[0]["metrics"]
    L = r["settings"]["wavelength_mm"]
    assert r["predicted"] == pytest.approx(_scaled(m0, L / 0.7))
    assert set(r["inside"]) == set(r["z"]) == set(RANGES["vertebra"])
    assert all(r["inside"][k] == (abs(r["z"][k]) <= 1) for k in r["z"])
    # a structure whose Conn.D came out above the centre gets the centre as its tune target
    assert r["settings"]["conn_d_target_mm3"] in (None, 3.5)
    assert (r["settings"]["conn_d_target_mm3"] is not None) == (r["metrics"]["Conn.D"] > 3.5)


def test_calibration_reproduces_its_recorded_metrics_from_its_seed(calibrated):
    per_type, _ = calibrated
    r = per_type["vertebra"]
    settings = {k: v for k, v in r["settings"].items() if k != "conn_d_target_mm3"}
    again = BUILD(settings)
    recorded = {k: r["metrics"][k] for k in LENGTH_POWER}
    assert {k: again[k] for k in LENGTH_POWER} == pytest.approx(recorded, rel=1e-9)
    assert again["largest_piece_fraction"] == r["metrics"]["largest_piece_fraction"]
    other = BUILD(settings | {"wavelength_mm": settings["wavelength_mm"] * 1.2})
    assert not np.isclose(other["Tb.Sp"], r["metrics"]["Tb.Sp"])


def test_calibration_needs_candidates():
    with pytest.raises(ValueError):
        calibrate(axes=AXES | {"keep_fractions": []})


def test_a_refinement_that_falls_apart_is_not_measured_nor_chosen():
    # a stand-in build: metrics scale exactly with L; below the reference L the network falls apart
    base = {"BV/TV": 15.0, "BS/TV": 2.5, "BS/BV": 20.0, "Conn.D": 3.0, "Tb.Th": 0.14, "Tb.Sp": 0.9}
    built = []

    def build(structure):
        L = structure["wavelength_mm"]
        built.append(L)
        if L < 0.7:
            nan = float("nan")
            return dict.fromkeys(base, nan) | {"largest_piece_fraction": 0.5, "seconds": 0.0}
        return _scaled(base, L / 0.7) | {"largest_piece_fraction": 1.0, "seconds": 0.0}

    per_type, _ = calibrate(build, refinements=3)
    r = per_type["vertebra"]
    # Tb.Th and Tb.Sp above their centres ask for a shorter wave, which falls apart: the
    # refinements stop there and the whole build at the reference wavelength stands
    assert len(built) == 2 and built[1] < 0.7
    assert r["settings"]["wavelength_mm"] == 0.7
    assert r["metrics"]["largest_piece_fraction"] == 1.0
    assert r["metrics"]["Tb.Sp"] == pytest.approx(0.9)


def test_the_cube_of_a_network_in_pieces_is_not_measured():
    m = BUILD(STRUCTURE | {"wavelength_mm": 0.7}, min_largest_piece=1.01)
    assert m["largest_piece_fraction"] <= 1.0
    assert all(np.isnan(m[k]) for k in LENGTH_POWER)


def test_the_next_candidates_are_refined_where_the_scaling_misses():
    r = RANGES["vertebra"]
    centre = {k: 0.5 * (lo + hi) for k, (lo, hi) in r.items()}
    # A is the centre itself at L = 0.6, but built anywhere but at the reference its BS/BV is half
    # again too high; B is the centre with a 5 % thicker Tb.Th at the reference 0.7 mm
    a_grid = _scaled(centre, 0.7 / 0.6)
    b_grid = centre | {"Tb.Th": 1.05 * centre["Tb.Th"]}

    def build(structure):
        L, whole = structure["wavelength_mm"], {"largest_piece_fraction": 1.0, "seconds": 0.0}
        if structure["keep_fraction"] == 0.3:
            if L == 0.7:
                return a_grid | whole
            m = _scaled(centre, L / 0.6)
            return m | {"BS/BV": 1.5 * m["BS/BV"]} | whole
        return _scaled(b_grid, L / 0.7) | whole

    def calibrated(n):
        per_type, _ = calibrate(build, axes=AXES | {"keep_fractions": [0.3, 0.4]}, refined_candidates=n)
        return per_type["vertebra"]

    one, two = calibrated(1), calibrated(2)
    # the scaling ranks A first; refined alone, its grid build at the reference is the best it has
    assert one["settings"]["keep_fraction"] == 0.3 and one["settings"]["wavelength_mm"] == 0.7
    assert two["settings"]["keep_fraction"] == 0.4
    assert max(abs(z) for z in two["z"].values()) < max(abs(z) for z in one["z"].values())
    assert all(two["inside"].values())
