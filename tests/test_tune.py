"""Stage tune (bonepipe.stages.tune): connectivity tuning by cutting the thinnest necks."""

import numpy as np
import pytest
from conftest import FIELD
from manifold3d import Manifold

from bonepipe.mesh.convert import from_manifold
from bonepipe.mesh.intersect import self_intersecting_faces
from bonepipe.mesh.measure import mesh_volume
from bonepipe.morphometry.mesh import interior_connectivity_density
from bonepipe.stages.tune import tune_connectivity

SETTINGS = {
    "tolerance": 0.05,
    "max_rounds": 6,
    "cut_radius_ratio": 0.8,
    "rays": 30,
    "cone_deg": 120.0,
    "sdf_sample_mm": 0.1,
    "margin_mm": 0.5,
}


# thin's rule for the cube (proportional, s from the structure, one pass)
THIN = {
    "mode": "proportional",
    "sdf_rays": 30,
    "sdf_cone_deg": 120.0,
    "sdf_sample_mm": 0.1,
    "spacing_mm": 0.1,
    "max_passes": 1,
    "tolerance": 0.05,
}


@pytest.fixture(scope="module")
def cube_thinned():
    """A 6 mm cube of bone through field, iso, clip, repair and one thinning pass: thinned surface, anchor."""
    from bonepipe.pipeline import thinned_structure

    structure = {k: FIELD[k] for k in ("spectral_width", "cone_half_angle_deg", "volume_fraction")}
    built = thinned_structure(
        from_manifold(Manifold.cube([6, 6, 6], center=True)),
        structure | {"wavelength_mm": 0.7, "keep_fraction": 0.45, "thickness_target_mm": 0.15},
        field={k: FIELD[k] for k in ("samples_per_mm", "buffer_mm", "n_waves", "restrict_to_bone")},
        thin=THIN,
        cortical_thickness_mm=0.25,
        clip_band_min_faces=12_000_000,
        seed=FIELD["global_seed"],
        bone="cube",
    )
    return built["thinned"], built["anchor"]


@pytest.mark.parametrize("fraction", [0.8, 0.6])
def test_tune_reaches_the_requested_conn_d(cube_thinned, fraction):
    thinned, anchor = cube_thinned
    tv = mesh_volume(anchor)
    _, first = tune_connectivity(thinned, anchor, conn_d_target_mm3=1e3, **SETTINGS)
    target = fraction * first["before"]["conn_d_mm3"]
    tuned, info = tune_connectivity(thinned, anchor, conn_d_target_mm3=target, **SETTINGS)
    before, after = info["before"], info["after"]
    assert abs(after["conn_d_mm3"] - target) <= 0.1 * target, info["rounds"]
    # measured again on the returned surface, as validate measures it
    assert np.isclose(interior_connectivity_density(tuned, anchor, 0.5, 0.2)["conn_d_mm3"], after["conn_d_mm3"])
    assert np.isclose((1 - tuned.euler_number / 2) / tv, after["whole_conn_d_mm3"])
    assert after["genus"] < before["genus"]
    assert abs(after["bv_tv_pct"] - before["bv_tv_pct"]) < 1.0
    assert tuned.is_watertight and tuned.is_winding_consistent and tuned.volume > 0
    assert len(self_intersecting_faces(tuned)) == 0


def test_tune_leaves_the_surface_without_a_target_or_below_it(cube_thinned):
    thinned, anchor = cube_thinned
    same, info = tune_connectivity(thinned, anchor, conn_d_target_mm3=None, **SETTINGS)
    assert same is thinned and info["stopped"] == "no target"
    same, info = tune_connectivity(thinned, anchor, conn_d_target_mm3=100.0, **SETTINGS)
    assert same is thinned and "nothing to cut" in info["stopped"] and info["after"] == info["before"]


@pytest.mark.parametrize(
    "bad", [{"conn_d_target_mm3": -1.0}, {"tolerance": 0.0}, {"max_rounds": 0}, {"cut_radius_ratio": 0.5}]
)
def test_tune_rejects_bad_settings(cube_thinned, bad):
    thinned, anchor = cube_thinned
    with pytest.raises(ValueError, match="cube"):
        tune_connectivity(thinned, anchor, **({"conn_d_target_mm3": 1.0} | SETTINGS | bad), bone="cube")


def test_tune_cli_links_the_surface_without_a_target(tmp_path):
    # no Conn.D target: the output is the thinned file itself (a hard link: no copy, no load)
    import json
    import os

    from bonepipe.cli import main
    from bonepipe.io.mesh import save_mesh

    thinned = tmp_path / "thinned.ply"
    save_mesh(from_manifold(Manifold.sphere(1.0, 16)), thinned)
    out, info = tmp_path / "tuned.ply", tmp_path / "tune.json"
    args = ["tune", "--mesh", str(thinned), "--anchor", str(thinned), "--out", str(out), "--info", str(info)]
    for flag, value in SETTINGS.items():
        args += [f"--{flag.replace('_', '-')}", str(value)]
    assert main([*args, "--threads", "1", "--most-threads", "1"]) == 0
    assert os.path.samefile(out, thinned) or out.read_bytes() == thinned.read_bytes()
    assert json.loads(info.read_text())["stopped"] == "no target"
