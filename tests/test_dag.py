"""The default workflow's DAG: every stage for all 46 built-in bones; lint clean."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("torso", "prepare", "field", "iso", "clip", "repair", "thin", "assemble", "voxelize", "validate", "render")


def run(tmp_path, *args):
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(ROOT / "Snakefile"), "--directory", str(tmp_path),
           *args]
    return subprocess.run(cmd, capture_output=True, text=True)


def test_dry_run_lists_every_stage_for_46_bones(tmp_path):
    res = run(tmp_path, "-n")
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout + res.stderr
    counts = dict(re.findall(r"^(\w+)\s+(\d+)$", out, flags=re.M))
    for stage in STAGES:
        assert counts.get(stage) == "46", (stage, counts.get(stage))
    for single in ("aggregate", "validation", "benchmarks", "figures"):
        assert counts.get(single) == "1"


def test_lint_is_clean(tmp_path):
    res = run(tmp_path, "--lint")
    assert res.returncode == 0
    assert "Congratulations, your workflow is in a good condition!" in res.stdout + res.stderr
    assert "Lints for" not in res.stdout + res.stderr


def test_memory_estimates_grow_with_the_bone_and_the_attempt():
    from bonepipe.resources import _CLIP_WHOLE_BASE_MB, _MODEL, estimate_mem_mb

    def info(scale):
        return {"inner_bbox_min_mm": [0, 0, 0], "inner_bbox_max_mm": [20 * scale] * 3,
                "outer_bbox_min_mm": [0, 0, 0], "outer_bbox_max_mm": [21 * scale] * 3,
                "inner": {"volume_mm3": 4000.0 * scale**3, "area_mm2": 1200.0 * scale**2}}

    for stage in _MODEL:
        small, big = (estimate_mem_mb(stage, info(s), 0.2, 0.1, 0.1) for s in (0.5, 2.0))
        base = _CLIP_WHOLE_BASE_MB if stage == "clip" else _MODEL[stage][0]  # small: the whole Boolean
        assert base <= small <= big
        assert estimate_mem_mb(stage, info(1.0), 0.2, 0.1, 0.1, attempt=2) >= \
            2 * estimate_mem_mb(stage, info(1.0), 0.2, 0.1, 0.1) - 1
    with pytest.raises(ValueError, match="unknown stage"):
        estimate_mem_mb("nope", info(1.0), 0.2, 0.1, 0.1)


def test_assemble_estimate_has_the_whole_and_the_band_regimes():
    from bonepipe import resources

    below = 0.5 * resources.ASSEMBLE_BAND_MIN_FACES / resources.THIN_FACES_PER_MM3
    whole = resources._ASSEMBLE_WHOLE_BASE_MB + resources._ASSEMBLE_WHOLE_MB_PER_MFACE * \
        0.5 * resources.ASSEMBLE_BAND_MIN_FACES / 1e6
    assert resources.assemble_mem_mb(below, 1e6) == pytest.approx(whole)  # surely whole
    far_above = 2 * resources.ASSEMBLE_BAND_MIN_FACES / resources.THIN_FACES_PER_MM3
    assert resources.assemble_mem_mb(far_above, 123.0) == 123.0  # surely the band
    near = 1.1 * resources.ASSEMBLE_BAND_MIN_FACES / resources.THIN_FACES_PER_MM3
    assert resources.assemble_mem_mb(near, 0.0) >= resources._ASSEMBLE_WHOLE_BASE_MB + \
        resources._ASSEMBLE_WHOLE_MB_PER_MFACE * resources.ASSEMBLE_BAND_MIN_FACES / 1e6 - 1e-9


def test_render_estimate_follows_the_part_behind_the_cut():
    from bonepipe.resources import _MODEL, estimate_mem_mb

    info = {"inner_bbox_min_mm": [0, 0, 0], "inner_bbox_max_mm": [40] * 3,
            "outer_bbox_min_mm": [0, 0, 0], "outer_bbox_max_mm": [41] * 3,
            "inner": {"volume_mm3": 20000.0, "area_mm2": 6000.0}}
    whole = estimate_mem_mb("render", info, 0.2, 0.1, 0.1)  # no fraction recorded: all of it
    quarter = estimate_mem_mb("render", dict(info, posterior_volume_fraction=0.25), 0.2, 0.1, 0.1)
    base, per_tv = _MODEL["render"][0], _MODEL["render"][3]
    assert whole - quarter == pytest.approx(0.75 * per_tv * 20000.0, abs=1.0)
    assert quarter >= base
    # the other stages do not look at it
    assert estimate_mem_mb("thin", dict(info, posterior_volume_fraction=0.25), 0.2, 0.1, 0.1) == \
        estimate_mem_mb("thin", info, 0.2, 0.1, 0.1)


def test_voxelize_estimate_follows_its_fullest_slab():
    from bonepipe.resources import _MODEL, estimate_mem_mb

    info = {"inner_bbox_min_mm": [0, 0, 0], "inner_bbox_max_mm": [40] * 3,
            "outer_bbox_min_mm": [0, 0, 0], "outer_bbox_max_mm": [41] * 3,
            "inner": {"volume_mm3": 20000.0, "area_mm2": 6000.0}}
    flat = estimate_mem_mb("voxelize", dict(info, slab_area_fraction=0.5), 0.2, 0.1, 0.1)
    tall = estimate_mem_mb("voxelize", dict(info, slab_area_fraction=0.1), 0.2, 0.1, 0.1)
    assert flat - tall == pytest.approx(0.4 * _MODEL["voxelize"][5] * 20000.0, abs=1.0)
    assert estimate_mem_mb("voxelize", info, 0.2, 0.1, 0.1) >= flat  # unrecorded: all of it
    assert estimate_mem_mb("render", dict(info, slab_area_fraction=0.1), 0.2, 0.1, 0.1) == \
        estimate_mem_mb("render", info, 0.2, 0.1, 0.1)


def test_clip_estimate_covers_the_whole_boolean_up_to_the_band_threshold():
    from bonepipe import resources

    whole_at_threshold = resources._CLIP_WHOLE_BASE_MB + resources._CLIP_WHOLE_MB_PER_MFACE * \
        resources.CLIP_BAND_MIN_FACES / 1e6
    tv_t6 = 18752.0  # full-size T6: 6.16 M iso faces, whole Boolean measured at 3271 MB
    assert resources.clip_mem_mb(tv_t6, 0.0) >= 1.1 * 3271
    assert resources.clip_mem_mb(tv_t6, 1e6) == resources.clip_mem_mb(tv_t6, 0.0)  # surely whole
    # just above the threshold the band path's estimate applies, never below the whole one at
    # the threshold (the surface may come out below it); well above it the band's alone
    just_above = 1.1 * resources.CLIP_BAND_MIN_FACES / resources.ISO_FACES_PER_MM3
    assert resources.clip_mem_mb(just_above, 0.0) == pytest.approx(whole_at_threshold)
    assert resources.clip_mem_mb(just_above, 2 * whole_at_threshold) == 2 * whole_at_threshold
    assert resources.clip_mem_mb(1e6, 100.0) == 100.0


def test_known_face_count_picks_the_boolean_path_as_the_stage_does():
    from bonepipe import resources

    threshold = resources.CLIP_BAND_MIN_FACES
    # full-size L1: TV 39,215 mm^3 predicts 13.3 M iso faces, within the band of doubt, so without
    # the count its estimate is the whole Boolean's at the threshold (8.4 GB; it ran the band
    # path on 12.36 M faces at 2.3 GB); with the count, the band's estimate alone
    tv_l1, band_mb = 39214.6, 3000.0
    whole_at_threshold = resources._CLIP_WHOLE_BASE_MB + resources._CLIP_WHOLE_MB_PER_MFACE * threshold / 1e6
    assert resources.clip_mem_mb(tv_l1, band_mb) == pytest.approx(whole_at_threshold)
    assert resources.clip_mem_mb(tv_l1, band_mb, input_faces=12_361_788) == band_mb
    # banded_booleans runs the whole Boolean below min_faces, the band from it on
    assert resources.clip_mem_mb(tv_l1, band_mb, input_faces=threshold) == band_mb
    assert resources.clip_mem_mb(tv_l1, band_mb, input_faces=threshold - 1) == pytest.approx(whole_at_threshold)
    # on the whole path the estimate never drops below what the real count implies
    small_tv = 1000.0  # predicts 0.34 M faces
    assert resources.clip_mem_mb(small_tv, 0.0, input_faces=2_000_000) == pytest.approx(
        resources._CLIP_WHOLE_BASE_MB + resources._CLIP_WHOLE_MB_PER_MFACE * 2.0)
    assert resources.clip_mem_mb(small_tv, 0.0, input_faces=1000) == resources.clip_mem_mb(small_tv, 0.0)
    # assemble likewise, from the thinned surface's count
    near = 1.1 * resources.ASSEMBLE_BAND_MIN_FACES / resources.THIN_FACES_PER_MM3
    assert resources.assemble_mem_mb(near, 123.0, input_faces=resources.ASSEMBLE_BAND_MIN_FACES + 1) == 123.0


def test_ply_face_count_reads_the_header(tmp_path):
    import trimesh

    from bonepipe.resources import ply_face_count

    mesh = trimesh.creation.icosphere(subdivisions=2)
    for encoding in ("binary", "ascii"):
        path = tmp_path / f"{encoding}.ply"
        path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding=encoding))
        assert ply_face_count(path) == len(mesh.faces) == 320
    points = tmp_path / "points.ply"
    points.write_bytes(trimesh.exchange.ply.export_ply(trimesh.PointCloud(mesh.vertices)))
    assert ply_face_count(points) is None
