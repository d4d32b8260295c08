"""The memory model of the rules: estimates that follow the bone and never fall below a measured peak."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bonepipe.resources.model import MODELLED_STAGES, estimate_mem_mb

DATA = Path(__file__).resolve().parent / "data"
GRIDS = {"field_spacing_mm": 0.2, "thin_spacing_mm": 0.1, "voxel_size_mm": 0.1}
BANDS = {"clip": 12_000_000, "assemble": 3_000_000}


def shape_of(scale, **over):
    s = {
        "inner_bbox_min_mm": [0, 0, 0],
        "inner_bbox_max_mm": [20 * scale] * 3,
        "outer_bbox_min_mm": [0, 0, 0],
        "outer_bbox_max_mm": [21 * scale] * 3,
        "tv_mm3": 4000.0 * scale**3,
        "inner_area_mm2": 1200.0 * scale**2,
    }
    return {**s, **over}


def estimate(stage, shape, **kw):
    return estimate_mem_mb(stage, shape, band_min_faces=BANDS.get(stage), **(GRIDS | kw))


@pytest.mark.parametrize("stage", sorted(MODELLED_STAGES))
def test_estimates_grow_with_the_bone_and_the_attempt(stage):
    small, mid, big = (estimate(stage, shape_of(s)) for s in (0.5, 1.0, 2.0))
    assert 0 < small <= mid <= big
    assert estimate(stage, shape_of(1.0), attempt=2) >= 2 * mid - 1


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="unknown stage"):
        estimate_mem_mb("nope", shape_of(1.0), **GRIDS)
    with pytest.raises(ValueError, match="band_min_faces"):
        estimate_mem_mb("clip", shape_of(1.0), **GRIDS)


@pytest.mark.parametrize("stage", ["clip", "assemble"])
def test_the_real_face_count_picks_the_boolean_path_as_the_stage_does(stage):
    shape = shape_of(3.0)
    n = BANDS[stage]
    whole, band = estimate(stage, shape, input_faces=n - 1), estimate(stage, shape, input_faces=n)
    assert whole != band
    # a threshold moved past the count moves the estimate with it
    assert abs(estimate_mem_mb(stage, shape, band_min_faces=n + 10, input_faces=n, **GRIDS) - whole) <= 1
    # without the count the path is predicted, and near the threshold both are covered
    predicted = estimate(stage, shape)
    near = [estimate(stage, shape, input_faces=f) for f in (n - 1, n)]
    if predicted not in near:
        assert predicted >= max(near) - 1


def test_assemble_on_a_known_thinned_surface_follows_its_face_count():
    # the full-size real scapula (BodyParts3D): 113.3 M thinned faces; its assemble peaked at
    # 15,203 MB at 948b3d0, 134 MB per M faces, the most of the bones measured (T6 112, the real
    # clavicle 100: more of a flat bone's faces lie in the band); the real T7, 43.9 M faces, 4,649 MB.
    scapula = {
        "tv_mm3": 65280.4,
        "inner_area_mm2": 31485.2,
        "inner_bbox_min_mm": [57.3, -102.6, 1184.2],
        "inner_bbox_max_mm": [166.2, 4.8, 1349.6],
        "outer_bbox_min_mm": [57.1, -102.8, 1184.0],
        "outer_bbox_max_mm": [166.5, 5.1, 1349.9],
    }
    thin = {**GRIDS, "thin_spacing_mm": 0.07}
    assert (
        estimate_mem_mb("assemble", scapula, band_min_faces=3_000_000, input_faces=113_296_356, **thin) >= 1.1 * 15_203
    )
    t7 = {
        **scapula,
        "tv_mm3": 25793.9,
        "inner_area_mm2": 8766.3,
        "inner_bbox_min_mm": [-37.0, -66.7, 1179.5],
        "inner_bbox_max_mm": [36.1, -0.9, 1241.6],
        "outer_bbox_min_mm": [-37.2, -67.0, 1179.3],
        "outer_bbox_max_mm": [36.3, -0.7, 1241.8],
    }
    assert estimate_mem_mb("assemble", t7, band_min_faces=3_000_000, input_faces=43_853_504, **thin) >= 1.1 * 4_649


@pytest.mark.parametrize("stage", ["render", "voxelize", "validate"])
def test_the_stages_after_assemble_are_estimated_from_their_predicted_faces_before_the_surface_exists(stage):
    """Before the trabecular surface exists (a bone's budget check), the mesh model at the faces
    predicted from TV: the estimate the stage gets once that many faces exist."""
    from bonepipe.resources.model import predicted_thinned_faces

    shape = shape_of(2.0)
    faces = int(predicted_thinned_faces(shape, GRIDS["thin_spacing_mm"]))
    assert abs(estimate(stage, shape) - estimate(stage, shape, input_faces=faces)) <= 1


def test_no_estimate_is_below_the_peak_of_a_recorded_job():
    jobs = pd.read_csv(DATA / "recorded_jobs.csv")
    assert len(jobs) >= 100 and set(jobs["stage"]) >= set(MODELLED_STAGES) - {"prepare", "field", "iso"}
    low = []
    for _, job in jobs.iterrows():
        faces = None if pd.isna(job["input_faces"]) else int(job["input_faces"])
        target = None if pd.isna(job["bv_tv_target_pct"]) else float(job["bv_tv_target_pct"])
        mb = estimate(job["stage"], json.loads(job["shape"]), input_faces=faces, bv_tv_target_pct=target)
        if mb < job["peak_mb"]:
            low.append(f"{job['source']} {job['bone']} {job['stage']}: {mb} MB < peak {job['peak_mb']:.0f} MB")
    assert not low, "\n".join(low)
    full = jobs[jobs["source"].str.startswith("full size")]
    ratio = np.array([estimate(j["stage"], json.loads(j["shape"])) / j["peak_mb"] for _, j in full.iterrows()])
    assert len(full) >= 50 and ratio.min() >= 1.0


def test_bone_shape_measures_the_inner_surface(egg_bone):
    from bonepipe.mesh.measure import mesh_area, mesh_volume
    from bonepipe.resources.shape import bone_shape

    outer, inner, _, _ = egg_bone
    s = bone_shape(outer, inner)
    assert s["tv_mm3"] == pytest.approx(mesh_volume(inner))
    assert s["inner_area_mm2"] == pytest.approx(mesh_area(inner))
    assert s["inner_bbox_max_mm"][2] - s["inner_bbox_min_mm"][2] == pytest.approx(6.7, abs=0.05)


def test_a_finer_thinning_grid_raises_the_thinned_mesh_stages_with_its_faces():
    shape = shape_of(2.0)
    for stage in ("thin", "assemble", "validate"):
        at = {s: estimate(stage, shape, thin_spacing_mm=s) for s in (0.1, 0.07)}
        assert at[0.07] > at[0.1]
    # the stages before thin do not hold its surface
    assert estimate("repair", shape, thin_spacing_mm=0.07) == estimate("repair", shape, thin_spacing_mm=0.1)


def test_tune_without_a_target_is_estimated_as_the_link_it_makes():
    # no Conn.D target: tune hard-links its input (157 MB logged on full-size T6)
    from bonepipe.resources.model import TUNE_LINK_MB

    shape = shape_of(1.0)
    assert estimate("tune", shape, tuning=False, attempt=2) == 2 * TUNE_LINK_MB
    assert estimate("tune", shape) > 10 * TUNE_LINK_MB


def test_benchmarks_table_reports_the_estimate_the_rule_reserved(tmp_path):
    # the rule's mem_mb read the face count of the job's input mesh; the table, made when that
    # temporary mesh is gone, finds it in the summary of the stage that made it
    from bonepipe.resources.inputs import recorded_input_faces
    from bonepipe.stages.benchmarks import benchmark_table

    shape, faces = shape_of(1.0), 53_772_800
    work = tmp_path / "results" / "B" / "work"
    work.mkdir(parents=True)
    (work / "shape.json").write_text(json.dumps(shape))
    (work / "assemble.json").write_text(
        json.dumps({"boolean": {"input_faces": faces}, "trabecular": {"n_faces": faces - 10}})
    )
    for rule in ("assemble", "render", "thin"):
        bench = tmp_path / "benchmarks" / "B" / f"{rule}.tsv"
        bench.parent.mkdir(parents=True, exist_ok=True)
        bench.write_text("s\tmax_rss\n12.5\t900\n")
    logs = tmp_path / "logs" / "B"
    logs.mkdir(parents=True)
    (logs / "assemble.log").write_text("12:00:00 INFO [B] assemble done in 12.5 s, peak memory 9609 MB\n")
    table = benchmark_table(
        tmp_path / "benchmarks", tmp_path / "results", tmp_path / "logs", **GRIDS, band_min_faces=BANDS
    ).set_index("rule")
    reserved = estimate("assemble", shape, input_faces=faces)
    assert reserved > estimate("assemble", shape)  # the face floor, not the TV model
    assert table.loc["assemble", "mem_mb_estimate"] == reserved
    assert table.loc["assemble", "peak_rss_mb"] == 9609
    assert table.loc["render", "mem_mb_estimate"] == estimate("render", shape, input_faces=faces - 10)
    assert table.loc["thin", "mem_mb_estimate"] == estimate("thin", shape)  # no repair.json
    assert recorded_input_faces(work, "thin") is None and recorded_input_faces(work, "field") is None


@pytest.mark.parametrize("stage", ["voxelize", "validate", "render"])
def test_the_mesh_stages_follow_their_faces_and_label_voxels_once_the_surface_exists(stage):
    from bonepipe.resources.model import (
        KERNEL_STAGES,
        KERNELS_MB,
        MESH_FLOOR_MB,
        MESH_MODEL,
        grid_points,
        retained_heap_factor,
    )

    base, per_mface, per_mvoxel = MESH_MODEL[stage]
    kernels = KERNELS_MB if stage in KERNEL_STAGES else 0  # numba's resident memory, where a kernel runs
    small, big = shape_of(1.0), shape_of(1.0, outer_bbox_max_mm=[42.0] * 3)
    # render too holds the whole trabecular surface (for its close-up and cut-away part), and its
    # heap keeps freed memory (bonepipe.heap)
    share = retained_heap_factor(stage, 40_000_000)
    for shape in (small, big):
        voxels = grid_points(shape["outer_bbox_min_mm"], shape["outer_bbox_max_mm"], GRIDS["voxel_size_mm"])
        expected = kernels + share * (base + per_mface * 40.0 + per_mvoxel * voxels / 1e6)
        assert estimate(stage, shape, input_faces=40_000_000) == int(np.ceil(expected))
    # twice the faces: the face term twice, whatever the TV model says
    assert estimate(stage, small, input_faces=80_000_000) - estimate(stage, small, input_faces=40_000_000) == (
        pytest.approx(40 * per_mface * share, abs=1)
    )
    assert (estimate(stage, big, input_faces=40_000_000) > estimate(stage, small, input_faces=40_000_000)) == (
        per_mvoxel > 0
    )
    # a small surface: no less than the stage's floor
    floor = MESH_FLOOR_MB.get(stage, 0.0) * retained_heap_factor(stage, 1_000_000) + kernels
    assert estimate(stage, small, input_faces=1_000_000) >= floor


@pytest.mark.parametrize("n_bones, peak_mb", [(10, 998), (50, 2491)])
def test_the_figures_estimate_is_within_its_band_of_measured_peaks(n_bones, peak_mb):
    from bonepipe.resources.model import figures_mem_mb

    # the figures job over the ten-bone validation build's display copies (159-230 k faces each),
    # and over five copies of each (8bf8558+)
    assert 1.1 <= figures_mem_mb(n_bones, 200_000) / peak_mb <= 1.5


def test_the_excursion_surface_density_is_the_reference_formula():
    """S_V = 2.309 exp(-xi^2 / 2) / L (../shared/reference/grf-excursion-sets.md), xi from Eq. (2)."""
    from bonepipe.randomfield import iso_level
    from bonepipe.resources.model import excursion_surface_density

    for wavelength, fraction in ((0.62, 0.7), (0.65, 0.5), (1.0, 0.2)):
        xi = iso_level(fraction)
        assert excursion_surface_density(wavelength, fraction) == pytest.approx(
            2.309 * np.exp(-xi * xi / 2) / wavelength, rel=1e-3
        )
    with pytest.raises(ValueError):
        excursion_surface_density(0.0, 0.5)


def test_the_predicted_thinned_faces_bound_those_of_the_full_size_validation_build():
    """From each type's field, the faces thin made on the ten full-size bones, 1.0-1.3 x over each."""
    from bonepipe.config import bone_type_settings, with_defaults
    from bonepipe.resources.model import predicted_thinned_faces

    config = with_defaults({"bone_sheet": "config/torso.tsv"})
    sheet = pd.read_csv(DATA.parents[1] / "config" / "torso.tsv", sep="\t", comment="#").set_index("name")
    jobs = pd.read_csv(DATA / "recorded_jobs.csv")
    built = jobs[(jobs["source"] == "validation_full_2026-12-23") & (jobs["stage"] == "assemble")]
    assert len(built) == 10
    for _, job in built.iterrows():
        field = bone_type_settings(config, sheet.loc[job["bone"], "type"])
        predicted = predicted_thinned_faces(
            json.loads(job["shape"]), 0.07, field["wavelength_mm"], field["volume_fraction"]
        )
        assert 1.0 <= predicted / job["input_faces"] <= 1.3, job["bone"]


def test_the_budget_check_estimates_from_the_field_bound_the_full_size_peaks():
    """Before any mesh exists (the bone's budget check), the estimates from its type's field bound
    the peaks of the ten full-size bones' mesh stages, and by no more than 1.8 x."""
    from bonepipe.config import bone_type_settings, with_defaults
    from bonepipe.resources import model

    config = with_defaults({"bone_sheet": "config/torso.tsv"})
    sheet = pd.read_csv(DATA.parents[1] / "config" / "torso.tsv", sep="\t", comment="#").set_index("name")
    jobs = pd.read_csv(DATA / "recorded_jobs.csv")
    built = jobs[
        jobs["source"].isin(["validation_full_2026-12-23", "render_b0c77bf_2026-12-24"])
        & jobs["stage"].isin(["thin", "assemble", "voxelize", "validate", "render"])
    ]
    assert len(built) == 50
    for _, job in built.iterrows():
        field = bone_type_settings(config, sheet.loc[job["bone"], "type"])
        mb = estimate(
            job["stage"],
            json.loads(job["shape"]),
            thin_spacing_mm=0.07,
            wavelength_mm=field["wavelength_mm"],
            volume_fraction=field["volume_fraction"],
        )
        # these peaks were recorded with glibc's defaults: a job that now keeps freed memory peaks
        # higher, by up to the factor its estimate carries (clip and assemble 1.12-1.23 x measured)
        faces = None if pd.isna(job["input_faces"]) else job["input_faces"]
        most = 1.8 * model.retained_heap_factor(job["stage"], faces)
        assert 1.0 <= mb / job["peak_mb"] <= most, (job["bone"], job["stage"], mb, job["peak_mb"])


def test_a_stage_that_keeps_freed_memory_reserves_for_the_heaps_growth(monkeypatch):
    from bonepipe.resources import model

    shape = shape_of(2.0)
    for stage, faces in (("clip", 20_000_000), ("assemble", 50_000_000), ("render", 50_000_000)):
        assert model.retained_heap_threshold_bytes(stage, faces) == 1 << 30
        kept = estimate(stage, shape, input_faces=faces)
        factor = model.RETAINED_HEAP[stage][2]
        monkeypatch.setitem(model.RETAINED_HEAP, stage, model.RETAINED_HEAP[stage][:2] + (1.0,))
        plain = estimate(stage, shape, input_faces=faces)
        monkeypatch.undo()
        assert kept - model.KERNELS_MB == pytest.approx(factor * (plain - model.KERNELS_MB), abs=2)
    # a scapula's assemble (113 M thinned faces, 15 GB) keeps glibc's defaults, as thin does
    assert model.retained_heap_threshold_bytes("assemble", 113_000_000) is None
    assert model.retained_heap_factor("assemble", 113_000_000) == 1.0
    assert model.retained_heap_threshold_bytes("thin", 8_000_000) is None
