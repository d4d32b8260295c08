"""User bones: the real Visible Human vertebrae in ../shared (OBJ, metres)."""

import pytest
from conftest import shared_path, snakemake

from bonepipe.io.mesh import load_mesh
from bonepipe.mesh.intersect import self_intersecting_faces
from bonepipe.stages.prepare import prepare_bone


# L3_body: its plain offset folds, and prepare tries the remeshed surface and a repair before more
# normal smoothing of the given one succeeds (about 20 s)
@pytest.mark.parametrize("name", ["L1_vertebra", pytest.param("L3_body", marks=pytest.mark.slow)])
def test_real_vertebra_prepares_in_mm(name):
    path = shared_path("data", "meshes", "lumbar-visible-human", f"{name}.obj")
    mesh = load_mesh(path, "m")
    assert mesh.is_watertight  # after merging the OBJ's duplicated vertices
    assert 10_000 < mesh.volume < 200_000  # mm^3: tens of cm^3
    outer, inner, _, info = prepare_bone(mesh, thickness_mm=0.25, bone=name)
    assert len(self_intersecting_faces(inner)) == 0
    assert info["outer"]["genus"] == (1 if name.endswith("vertebra") else 0)
    # shell volume ~ area x thickness (curvature makes it a little less)
    assert 0.9 < info["shell_volume_over_area_thickness"] <= 1.01


def test_bone_sheet_rejects_bad_rows(tmp_path):
    sheet = tmp_path / "bones.tsv"
    sheet.write_text("name\ttype\tpath\tunits\nfemur\tlongbone\tx.stl\tmm\n")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"bone_sheet: {sheet}\n")
    res = snakemake(tmp_path, "-n", "--configfile", cfg)
    assert res.returncode != 0
    out = res.stdout + res.stderr
    assert "femur: type 'longbone' is not one of" in out  # one line naming the bone and the problem
