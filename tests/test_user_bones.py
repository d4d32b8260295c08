"""User bones: the real Visible Human vertebrae in ../shared (OBJ, metres)."""

import pytest

from bonepipe import meshutil, prepare
from conftest import shared_path


@pytest.mark.parametrize("name", ["L1_vertebra", "L3_body"])
def test_real_vertebra_prepares_in_mm(name):
    path = shared_path("data", "meshes", "lumbar-visible-human", f"{name}.obj")
    mesh = meshutil.load_mesh(path, "m")
    assert mesh.is_watertight  # after merging the OBJ's duplicated vertices
    assert 10_000 < mesh.volume < 200_000  # mm^3: tens of cm^3
    outer, inner, info = prepare.prepare_bone(mesh, 0.25, name)
    assert prepare.count_self_intersections(inner) == 0
    assert info["outer"]["genus"] == (1 if name.endswith("vertebra") else 0)
    # shell volume ~ area x thickness (curvature makes it a little less)
    assert 0.9 < info["shell_volume_over_area_thickness"] <= 1.01


def test_bone_sheet_rejects_bad_rows(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    sheet = tmp_path / "bones.tsv"
    sheet.write_text("name\ttype\tpath\tunits\nfemur\tlongbone\tx.stl\tmm\n")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"bone_sheet: {sheet}\n")
    res = subprocess.run([sys.executable, "-m", "snakemake", "--snakefile", str(root / "Snakefile"), "-n",
                          "--directory", str(tmp_path), "--configfile", str(cfg)], capture_output=True, text=True)
    assert res.returncode != 0
    assert "unknown type for ['femur']" in res.stdout + res.stderr
