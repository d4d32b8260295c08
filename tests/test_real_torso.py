"""The real-anatomy torso: the BodyParts3D chest bones in src/bonepipe/phantom/bodyparts3d and their bone sheet,
config/torso_real.tsv."""

import fnmatch
import gzip
import re
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh
from conftest import shared_path, snakemake

from bonepipe.config import check_bone_sheet
from bonepipe.io.mesh import load_mesh
from bonepipe.io.nifti import ras_matrix
from bonepipe.mesh.convert import to_manifold
from bonepipe.mesh.intersect import self_intersecting_faces
from bonepipe.mesh.topology import is_closed_oriented
from bonepipe.stages.prepare import prepare_bone

ROOT = Path(__file__).resolve().parents[1]
SHEET = ROOT / "config" / "torso_real.tsv"
DATA = ROOT / "src" / "bonepipe" / "phantom" / "bodyparts3d"
SIDES = {"L": "left", "R": "right"}


def expected_bones() -> dict[str, tuple[str, str]]:
    """Bone name -> (type, the BodyParts3D file's bone prefix)."""
    out = {f"T{i}": ("vertebra", f"vertebra_T{i:02d}") for i in range(1, 13)}
    out |= {f"rib_{s}{i}": ("rib", f"rib_{side}_{i:02d}") for s, side in SIDES.items() for i in range(1, 13)}
    out |= {f"sternum_{p}": ("sternum", f"sternum_{p}") for p in ("manubrium", "body", "xiphoid")}
    for kind in ("clavicle", "scapula"):
        out |= {f"{kind}_{s}": (kind, f"{kind}_{side}") for s, side in SIDES.items()}
    return out


def read_sheet() -> pd.DataFrame:
    # as rules/common.smk reads it
    return pd.read_csv(SHEET, sep="\t", dtype=str, comment="#").fillna("").set_index("name", drop=False)


@pytest.fixture(scope="module")
def meshes() -> dict:
    """Every bone of the sheet, loaded as the prepare rule loads it."""
    sheet = read_sheet()
    return {name: load_mesh(ROOT / row["path"], row["units"]) for name, row in sheet.iterrows()}


def test_sheet_lists_the_43_bones_with_their_files_and_types():
    sheet = read_sheet()
    check_bone_sheet(sheet.to_dict("records"), SHEET)
    expected = expected_bones()
    assert sorted(sheet.index) == sorted(expected) and len(sheet) == 43
    for name, row in sheet.iterrows():
        kind, prefix = expected[name]
        assert row["type"] == kind, name
        assert row["units"] == "mm" and row["axes"] == "LPS", name
        # relative to the repository, which the workflow falls back to from any working directory
        path = ROOT / row["path"]
        assert not Path(row["path"]).is_absolute() and path.is_file(), name
        assert path.parent == DATA and path.name.startswith(prefix + "__") and path.name.endswith(".obj.gz"), name
    assert len(set(sheet["path"])) == 43
    assert sorted(p.name for p in DATA.glob("*.obj.gz")) == sorted(Path(p).name for p in sheet["path"])


@pytest.mark.workflow
def test_workflow_takes_the_sheet_from_another_directory(tmp_path):
    # relative paths (the sheet's and its surfaces') fall back to the repository (rules/common.smk)
    res = snakemake(tmp_path, "-n", "-p", "--until", "prepare", "--config", "bone_sheet=config/torso_real.tsv")
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout + res.stderr
    assert dict(re.findall(r"^(\w+)\s+(\d+)$", out, flags=re.M)).get("prepare") == "43"
    inputs = set(re.findall(r"prepare --bone \S+ --mesh (\S+)", out))
    assert len(inputs) == 43 and all(Path(p).parent == DATA and Path(p).is_file() for p in inputs)


def test_license_and_source_ship_with_the_surfaces():
    attribution = (
        "BodyParts3D, (c) The Database Center for Life Science licensed under CC Attribution-Share Alike 2.1 Japan"
    )
    for text in ((DATA / "LICENSE").read_text(), (DATA / "SOURCE.md").read_text(), SHEET.read_text()):
        assert attribution in " ".join(text.replace("#", " ").split()), "attribution missing"
    assert "Creative Commons Attribution-Share Alike 2.1 Japan" in (DATA / "LICENSE").read_text()
    # package data of bonepipe.phantom: every shipped file matches a pattern of pyproject.toml
    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    shipped = [f"bodyparts3d/{p.name}" for p in DATA.iterdir()]
    assert all(any(fnmatch.fnmatch(f, pat) for pat in patterns["bonepipe.phantom"]) for f in shipped)
    assert len(shipped) == 45


def test_surfaces_are_the_originals_gzipped():
    originals = shared_path("data", "meshes", "bodyparts3d")
    for path in DATA.glob("*.obj.gz"):
        with gzip.open(path, "rb") as fh:
            assert fh.read() == (originals / path.name.removesuffix(".gz")).read_bytes(), path.name


def test_bones_load_closed_in_mm_in_the_stated_frame(meshes):
    volumes = {}
    centres = {}
    for name, mesh in meshes.items():
        assert mesh.is_watertight and mesh.is_winding_consistent, name
        assert mesh.volume > 0, name
        volumes[name] = mesh.volume / 1000.0  # cm^3
        centres[name] = mesh.bounds.mean(axis=0)
    # mm: bones of 2-80 cm^3 (metres or cm would be off by 10^3 or more), 1086 cm^3 in all
    assert all(2.0 < v < 80.0 for v in volumes.values())
    assert sum(volumes.values()) == pytest.approx(1085.7, rel=1e-3)
    assert volumes["T7"] == pytest.approx(28.0, rel=0.05) and volumes["scapula_L"] == pytest.approx(73.0, rel=0.02)
    # +z superior: the spine runs down from T1 to T12, the sternum from manubrium to xiphoid
    z = [centres[f"T{i}"][2] for i in range(1, 13)]
    assert np.all(np.diff(z) < 0)
    assert centres["sternum_manubrium"][2] > centres["sternum_body"][2] > centres["sternum_xiphoid"][2]
    assert 1000.0 < min(z) and max(z) < 1500.0  # the thorax, in mm above the feet
    # +x the subject's left
    left = [name for name in centres if "_L" in name]  # rib_L*, clavicle_L, scapula_L
    assert len(left) == 14
    for name in left:
        assert centres[name][0] > 20.0, name
        assert centres[name.replace("_L", "_R")][0] < -20.0, name
    # +y posterior: the spine lies behind the sternum; in RAS+ by the sheet's axes code, in front
    assert min(centres[f"T{i}"][1] for i in range(1, 13)) > centres["sternum_body"][1] + 50.0
    ras = {name: ras_matrix("LPS") @ centre for name, centre in centres.items()}
    assert ras["T7"][1] < ras["sternum_body"][1] and ras["clavicle_L"][0] < 0 < ras["clavicle_R"][0]
    # sternum_body: its shell and 9 zero-volume slivers beside it
    assert len(meshes["sternum_body"].split(only_watertight=False)) == 10


def crossing_faces(mesh):
    """Self-intersecting faces, less the false alarms of PyMeshLab's test.

    It also flags exactly coplanar triangles near each other that do not overlap; isotropic remeshing of
    a large flat facet leaves many (553 on the remeshed manubrium). Moving every vertex by 1e-6 mm clears
    those and keeps any real crossing.
    """
    jitter = np.random.default_rng(0).normal(scale=1e-6, size=mesh.vertices.shape)
    return self_intersecting_faces(trimesh.Trimesh(mesh.vertices + jitter, mesh.faces, process=False))


def check_prepared(name, mesh, outer, inner, anchor, info):
    """The prepare stage's surfaces of a real bone are closed, nested and a shell of about area x thickness."""
    for surface in (outer, inner, anchor):
        assert is_closed_oriented(surface), name
        assert surface.volume > 0, name
    assert len(crossing_faces(inner)) == 0, name
    assert len(crossing_faces(outer)) == 0, name  # the phantom's outer surface: remeshed ones re-patched
    # inner inside the outer: nothing of it outside (Boolean round-off aside)
    assert (to_manifold(inner) - to_manifold(outer)).volume() < 1e-3 * inner.volume, name
    assert 0.8 < inner.volume / outer.volume < 0.97, name
    assert 0.85 < info["shell_volume_over_area_thickness"] < 1.0, name
    # remeshing changes the volume by well under 1 %
    assert outer.volume == pytest.approx(mesh.volume, rel=0.01), name


# the slow tier prepares all 43 (about 5 minutes on one core); rib_R5 (1-2 min), the manubrium (~30 s), the
# xiphoid (~5 s) and sternum_body are remeshed; sternum_body loses its 9 slivers, and its remeshed offset, whose
# self-intersecting faces the whole repair procedure could not remove, is repaired locally since bcbcdcc
REMESHED = ("rib_R5", "sternum_manubrium", "sternum_xiphoid", "sternum_body")
FAST = ("T7", "rib_L6", "clavicle_R")


@pytest.mark.parametrize(
    "name", [n if n in FAST else pytest.param(n, marks=pytest.mark.slow) for n in expected_bones()]
)
def test_real_bone_prepares(name, meshes):
    mesh = meshes[name]
    outer, inner, anchor, info = prepare_bone(mesh, thickness_mm=0.25, bone=name)
    check_prepared(name, mesh, outer, inner, anchor, info)
    # sternum_body: 9 zero-volume slivers, 2 of them at its 23 self-crossing faces (re-patched with those)
    assert info["sliver_components_removed"] == (7 if name == "sternum_body" else 0)
    assert info["outer"]["n_components"] == 1
    assert (info["remeshed_faces"] is not None) == (name in REMESHED)
    # the vertebral foramen; sternum_body's remeshed shell keeps none of the 8 handles its given shell has
    # (7 closed by its crossings in the given shell's offset, before bcbcdcc)
    assert info["inner"]["genus"] == (1 if mesh.euler_number == 0 and name != "sternum_body" else 0)
