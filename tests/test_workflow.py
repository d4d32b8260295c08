"""End to end: config/test.yaml through snakemake, then reruns."""

import json
import re
import shutil
from pathlib import Path

import nibabel as nib
import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import snakemake as run_snakemake

from bonepipe.io.mesh import load_mesh
from bonepipe.mesh.convert import to_manifold

ROOT = Path(__file__).resolve().parents[1]
TEST_CONFIG = ROOT / "config" / "test.yaml"
KEYS = ("BV/TV", "BS/TV", "BS/BV", "Conn.D", "TV", "BV", "BS", "genus", "euler_characteristic")

pytestmark = pytest.mark.workflow


def snakemake(workdir, *args):
    return run_snakemake(
        workdir, "--configfile", TEST_CONFIG, "--cores", 2, "--resources", "mem_mb=20000", *args, cwd=workdir
    )


def planned_jobs(result):
    """(rule, bone) pairs of a dry run's plan."""
    jobs = re.findall(r"rule (\w+):\n(?:    .*\n)*?    wildcards: bone=(\w+)", result.stdout + result.stderr)
    return set(jobs)


@pytest.fixture(scope="module")
def built(built_test_torso):
    return built_test_torso


def test_bones_are_three_types(built):
    work, bones = built
    sheet = pd.read_csv(ROOT / "config" / "torso.tsv", sep="\t", comment="#").set_index("name")
    assert len(set(sheet.loc[bones, "type"])) >= 3


def test_meshes_watertight_manifold_positive(built):
    work, bones = built
    for bone in bones:
        for name in ("trabecular", "bone", "cortical", "marrow"):
            mesh = load_mesh(work / "results" / bone / f"{name}.ply")
            assert mesh.is_watertight and mesh.is_winding_consistent, (bone, name)
            to_manifold(mesh, f"{bone} {name}")  # raises unless a closed 2-manifold
            assert mesh.volume > 0, (bone, name)


def test_meshes_load_closed_in_every_reader(built):
    """trimesh's default loader (it merges vertices within 1e-8 mm), PyMeshLab and VTK read each output mesh
    as a closed, consistently oriented surface: no two vertices at one position (no pinch points)."""
    import pymeshlab
    import pyvista as pv
    import trimesh

    work, bones = built
    for bone in bones:
        for name in ("trabecular", "bone", "cortical", "marrow"):
            path = work / "results" / bone / f"{name}.ply"
            raw = trimesh.load(path, process=False)
            rounded = np.round(raw.vertices, 8)  # trimesh's merge tolerance
            assert len(np.unique(rounded, axis=0)) == len(raw.vertices), (bone, name, "coincident vertices")
            merged = trimesh.load(path)
            assert merged.is_watertight and merged.is_winding_consistent, (bone, name, "trimesh")
            ms = pymeshlab.MeshSet()
            ms.load_new_mesh(str(path))
            topo = ms.get_topological_measures()
            assert topo["boundary_edges"] == 0 and topo["non_two_manifold_edges"] == 0, (bone, name, topo)
            assert topo["non_two_manifold_vertices"] == 0, (bone, name, topo)
            surf = pv.read(path)
            assert surf.n_open_edges == 0 and surf.is_manifold, (bone, name, "VTK")


def test_trabeculae_inside_inner_surface_and_fused(built):
    work, bones = built
    for bone in bones:
        d = work / "results" / bone
        trab = load_mesh(d / "trabecular.ply")
        inner = load_mesh(d / "inner.ply")
        outside = to_manifold(trab) - to_manifold(inner)
        assert outside.volume() < 1e-5 * trab.volume + 1e-4, bone
        assembled = json.loads((d / "work" / "assemble.json").read_text())
        assert assembled["bone"]["solid_pieces"] == 1, bone  # trabeculae touch the cortex


def test_labels_agree_with_meshes(built):
    work, bones = built
    for bone in bones:
        d = work / "results" / bone
        img = nib.load(d / "labels.nii.gz")
        labels = np.asarray(img.dataobj)
        voxel = float(img.header.get_zooms()[0])
        assert voxel == pytest.approx(0.1)
        assert np.allclose(np.abs(np.diag(img.affine)[:3]), 0.1)
        assert set(np.unique(labels)) <= {0, 1, 2, 3}
        counts = np.bincount(labels.ravel(), minlength=4) * voxel**3
        trab = load_mesh(d / "trabecular.ply").volume
        cort = load_mesh(d / "cortical.ply").volume
        bone_v = load_mesh(d / "bone.ply").volume
        marrow = load_mesh(d / "marrow.ply").volume
        assert counts[2] == pytest.approx(trab, rel=0.03), bone
        assert counts[1] == pytest.approx(cort, rel=0.03), bone
        assert counts[1] + counts[2] == pytest.approx(bone_v, rel=0.03), bone
        assert counts[3] == pytest.approx(marrow, rel=0.03), bone


def test_metrics_and_table(built):
    work, bones = built
    for bone in bones:
        m = json.loads((work / "results" / bone / "metrics.json").read_text())
        for key in KEYS:
            assert isinstance(m[key], (int, float)), (bone, key)
        assert 0 < m["BV/TV"] < 100
        assert m["BS/TV"] == pytest.approx(m["BS"] / m["TV"])
        assert m["units"]["BV/TV"] == "%"
    table = pd.read_csv(work / "results" / "morphometry.csv")
    assert list(table.columns[:1]) == ["bone"]
    assert sorted(table["bone"]) == sorted(bones)
    bench = pd.read_csv(work / "results" / "benchmarks.csv")
    assert list(bench.columns[:4]) == ["bone", "rule", "s", "max_rss_mb"]
    assert {"field", "thin", "validate"} <= set(bench["rule"])
    # every stage's job logs its own peak (the kernel's high-water mark of the whole job), which
    # no sample taken by snakemake can exceed by more than the shell around it
    stages = bench[bench["rule"].isin(["field", "iso", "clip", "repair", "thin", "assemble", "voxelize", "validate"])]
    assert (stages["peak_rss_mb"] > 50).all()
    assert (stages["peak_rss_mb"] >= 0.8 * stages["max_rss_mb"]).all()


def test_larger_bones_jobs_go_first_once_their_shapes_exist(tmp_path):
    # run.sh's first phase (prepare and shape), then the plan of the rest: every job from field on
    # carries its bone's TV (cm^3) as its priority, so the largest bone's chain starts first
    res = snakemake(tmp_path, "--until", "shape")
    assert res.returncode == 0, res.stderr[-3000:]
    plan = snakemake(tmp_path, "--dry-run")
    assert plan.returncode == 0, plan.stderr[-3000:]
    blocks = re.split(r"^\s*(?:local)?rule ", plan.stdout + plan.stderr, flags=re.M)[1:]
    priorities = {}
    for block in blocks:
        rule, bone = block.split(":", 1)[0], re.search(r"wildcards: bone=(\w+)", block)
        if bone:
            found = re.search(r"priority: ([\d.]+)", block)
            priorities[rule, bone.group(1)] = float(found.group(1)) if found else 0.0
    tv_cm3 = {
        b: json.loads((tmp_path / "results" / b / "work" / "shape.json").read_text())["tv_mm3"] / 1000
        for b in {b for _, b in priorities}
    }
    assert len(tv_cm3) == 3 and len(set(np.round(list(tv_cm3.values()), 3))) == 3
    assert {r for r, _ in priorities} >= {"field", "iso", "clip", "thin", "assemble", "voxelize", "validate"}
    for (rule, bone), priority in priorities.items():
        assert priority == pytest.approx(tv_cm3[bone], abs=1e-3), (rule, bone)


def test_second_run_does_nothing(built):
    work, _ = built
    res = snakemake(work, "--dry-run")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Nothing to be done" in res.stdout + res.stderr


def test_deleting_one_bone_rebuilds_it_alone(built):
    work, bones = built
    victim, others = bones[0], bones[1:]
    before = {b: (work / "results" / b / "metrics.json").stat().st_mtime_ns for b in others}
    old = json.loads((work / "results" / victim / "metrics.json").read_text())
    shutil.rmtree(work / "results" / victim)  # every output and intermediate of that bone
    plan = snakemake(work, "--dry-run")
    jobs = planned_jobs(plan)
    assert jobs, plan.stdout[-3000:]
    assert {bone for _, bone in jobs} == {victim}
    res = snakemake(work)
    assert res.returncode == 0, res.stderr[-3000:]
    for b in others:
        assert (work / "results" / b / "metrics.json").stat().st_mtime_ns == before[b]
    new = json.loads((work / "results" / victim / "metrics.json").read_text())
    # same seed, same bone: the rebuilt model is the same, bit for bit
    assert new["BV"] == old["BV"] and new["BS"] == old["BS"]
    assert new["genus"] == old["genus"]


def test_report_has_tables_and_images(built):
    work, bones = built
    res = snakemake(work, "--report", str(work / "report.html"))
    assert res.returncode == 0, res.stderr[-3000:]
    html = (work / "report.html").read_text(errors="replace")
    for name in ("validation.csv", "morphometry.csv", "benchmarks.csv", "torso.png", "thickness_histograms.png"):
        assert name in html, name
    for bone in bones:
        assert f"{bone}" in html
    assert html.count("cutaway.png") >= len(bones) and html.count("thickness.png") >= len(bones)
    assert "data:image/png;base64" in html or "iVBORw0KGgo" in html  # the PNGs are embedded
    table = pd.read_csv(work / "results" / "validation.csv")
    assert list(table.columns[:7]) == "bone_type metric model_mean range_low range_high inside epsilon_pct".split()
    # the paper's six, and the vertebra's fabric (a row beyond its tables)
    assert set(table["metric"]) == {"BV/TV", "BS/TV", "Conn.D", "BS/BV", "Tb.Th", "Tb.Sp", "DA"}
    assert set(table.loc[table["metric"] == "DA", "bone_type"]) == {"vertebra"}


def test_rendered_images_are_not_blank(built):
    from PIL import Image

    work, bones = built
    for path in [work / "results" / "torso.png"] + [work / "results" / b / "cutaway.png" for b in bones]:
        img = np.asarray(Image.open(path).convert("L"), dtype=float)
        assert img.std() > 5, path  # something was drawn on the white background


CT_SMALL = {
    "bones": None,  # the test build's first bone
    "slab_mm": 4.0,
    "body_diameter_mm": 60.0,
    "protocol": {"views": 200, "collimation_mm": 2.4},
    "recons": {
        "bone": {"kernel": "bone", "fov_mm": 30.0, "image_size": 256, "slice_mm": 0},
        "chest": {"kernel": "soft", "fov_mm": 60.0, "image_size": 128, "slice_mm": 1.0},
    },
    "roi_mm": 3.0,
}


def test_ct_pilot_on_a_small_bone(built):
    """The ct target: phantom, three systems' scans, image morphometry and the report, on a 35 % bone."""
    work, bones = built
    config = yaml.safe_load(TEST_CONFIG.read_text())
    config["ct"] = {**CT_SMALL, "bones": [bones[0]]}
    path = work / "ct.yaml"
    path.write_text(yaml.safe_dump(config))
    res = run_snakemake(work, "ct", "--configfile", path, "--cores", 2, "--resources", "mem_mb=20000", cwd=work)
    assert res.returncode == 0, res.stderr[-5000:]
    ct = work / "results" / "ct"
    info = json.loads((ct / bones[0] / "phantom_info.json").read_text())
    assert abs(info["trabecular_volume_error_pct"]) < 0.5 and info["max_fraction_sum_error"] < 1e-6
    for system in ("EID", "PCD_UHR", "PCD_HR"):
        img = nib.load(ct / bones[0] / f"{system}_chest.nii.gz")
        hu = np.asarray(img.dataobj)
        # soft tissue (ICRU muscle, about +40 HU at 70 keV) fills the body around the bone; air outside it
        assert -60 < np.median(hu[hu > -500]) < 140, system
        assert np.median(hu[hu < -500]) < -900, system
        assert hu.max() > 300, system  # the cortical shell and the wire, blurred by the smooth kernel
    table = pd.read_csv(ct / "image_vs_truth.csv")
    assert list(table.columns) == "bone system recon metric image truth bias_pct".split()
    assert len(table[table["metric"] == "Tb.Th_mm"]) == 6
    mtf = table[table["metric"] == "MTF10_lp_mm"].set_index(["system", "recon"])["image"]
    assert mtf[("PCD_UHR", "bone")] > mtf[("EID", "bone")]
    for name in ("panels.png", "mtf.png"):
        assert (ct / name).stat().st_size > 10_000
