"""Broken bone surfaces get a clear answer: a logged repair, or a one-line refusal naming the bone and the
problem with nothing written (the prepare stage's command, as its rule runs it); and in a workflow run the
other bones carry on."""

import numpy as np
import pytest
import trimesh
from conftest import snakemake

from bonepipe.cli import main
from bonepipe.io.mesh import load_mesh

THICKNESS_MM = 0.8
# over a 3 mm ball's largest job estimate (render's floor: 2,710 MB with its job), under a 25 mm ball's
BUDGET_MB = 3000


def ball(radius=10.0, centre=(0.0, 0.0, 0.0), subdivisions=4):
    mesh = trimesh.creation.icosphere(subdivisions, radius=radius)
    mesh.apply_translation(centre)
    return mesh


def raw(vertices, faces):
    return trimesh.Trimesh(np.asarray(vertices, dtype=float), np.asarray(faces), process=False)


def prepare(tmp_path, bone, mesh_path, units="mm", capsys=None):
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    argv = ["prepare", "--bone", bone, "--mesh", str(mesh_path), "--units", units]
    argv += ["--thickness-mm", str(THICKNESS_MM), "--extent-range-mm", "3", "1000", "--log", str(out / "log")]
    for name in ("outer", "inner", "anchor"):
        argv += [f"--{name}", str(out / f"{name}.ply")]
    argv += ["--info", str(out / "info.json")]
    rc = main(argv)
    written = sorted(p.name for p in out.iterdir() if p.name != "log")
    return rc, written, (out / "log").read_text(), out


def refused(tmp_path, capsys, bone, path, *parts, units="mm"):
    rc, written, _, _ = prepare(tmp_path, bone, path, units)
    err = capsys.readouterr().err.strip()
    assert rc == 1 and written == [], (rc, written)
    assert "Traceback" not in err, err
    err = err.splitlines()[-1]  # the log's lines to stderr come first
    assert err.startswith(f"bonepipe prepare: {bone}: "), err
    for part in parts:
        assert part in err, (part, err)


def repaired(tmp_path, bone, path, *parts):
    rc, written, log, out = prepare(tmp_path, bone, path)
    assert rc == 0, log
    assert written == ["anchor.ply", "info.json", "inner.ply", "outer.ply"]
    for part in parts:
        assert part in log, (part, log)
    outer = load_mesh(out / "outer.ply")
    assert outer.is_watertight and outer.is_winding_consistent and outer.volume > 0
    assert len(np.unique(outer.vertices, axis=0)) == len(outer.vertices)  # no coincident vertices
    return outer


def test_empty_file(tmp_path, capsys):
    (tmp_path / "b.stl").write_bytes(b"")
    refused(tmp_path, capsys, "empty", tmp_path / "b.stl", "empty file")


def test_truncated_binary_stl(tmp_path, capsys):
    ball().export(tmp_path / "b.stl")
    data = (tmp_path / "b.stl").read_bytes()
    (tmp_path / "b.stl").write_bytes(data[: len(data) // 2])
    refused(tmp_path, capsys, "cut", tmp_path / "b.stl", "truncated or corrupt binary STL", "5120 triangles")


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_coordinates(tmp_path, capsys, value):
    m = ball()
    v = m.vertices.copy()
    v[5] = value
    raw(v, m.faces).export(tmp_path / "b.ply")
    refused(tmp_path, capsys, "nan", tmp_path / "b.ply", "1 vertices have non-finite coordinates")


def test_missing_file_and_unknown_format(tmp_path, capsys):
    refused(tmp_path, capsys, "gone", tmp_path / "none.stl", "file not found")
    (tmp_path / "b.xyz").write_text("1 2 3\n")
    refused(tmp_path, capsys, "xyz", tmp_path / "b.xyz", "unsupported mesh format '.xyz'")


def test_holes(tmp_path, capsys):
    m = ball()
    m.update_faces(np.arange(len(m.faces)) > 20)
    m.export(tmp_path / "b.ply")
    refused(tmp_path, capsys, "holed", tmp_path / "b.ply", "not closed", "boundary edges (holes)")


def test_non_manifold_edge(tmp_path, capsys):
    m = ball()
    a, b = m.edges_unique[0]
    v = np.vstack([m.vertices, [[0.0, 0.0, 30.0]]])
    raw(v, np.vstack([m.faces, [[a, b, len(v) - 1]]])).export(tmp_path / "b.ply")
    refused(tmp_path, capsys, "fin", tmp_path / "b.ply", "1 non-manifold edges")


def test_inverted_and_mixed_orientation_are_fixed(tmp_path):
    m = ball()
    m.invert()
    m.export(tmp_path / "inv.ply")
    outer = repaired(tmp_path, "inv", tmp_path / "inv.ply", "oriented inward: faces inverted")
    assert outer.volume == pytest.approx(ball().volume, rel=1e-9)
    f = ball().faces.copy()
    f[::3] = f[::3, ::-1]
    raw(ball().vertices, f).export(tmp_path / "mixed.ply")
    repaired(tmp_path, "mixed", tmp_path / "mixed.ply", "winding was inconsistent")


def test_non_manifold_vertex_is_split(tmp_path):
    """Two balls touching at one shared vertex: split, the copies apart, both pieces kept (logged)."""
    a, b = ball(), ball(centre=(0.0, 0.0, 20.0))
    top, bottom = int(a.vertices[:, 2].argmax()), int(b.vertices[:, 2].argmin())
    faces = np.vstack([a.faces, b.faces + len(a.vertices)])
    faces[faces == bottom + len(a.vertices)] = top
    raw(np.vstack([a.vertices, b.vertices]), faces).export(tmp_path / "b.ply")
    outer = repaired(tmp_path, "touch", tmp_path / "b.ply", "split 1 non-manifold vertices", "the bone has 2 pieces")
    assert outer.body_count == 2


def test_overlapping_pieces_are_merged_into_their_union(tmp_path):
    trimesh.util.concatenate([ball(), ball(centre=(8.0, 0.0, 0.0))]).export(tmp_path / "b.ply")
    outer = repaired(tmp_path, "overlap", tmp_path / "b.ply", "2 overlapping pieces", "merged into their union")
    # two balls of radius 10 whose centres are 8 apart: their lens counts once
    r, d = 10.0, 8.0
    union = 2 * (4 / 3 * np.pi * r**3) - np.pi * (4 * r + d) * (2 * r - d) ** 2 / 12
    assert outer.volume == pytest.approx(union * ball().volume / (4 / 3 * np.pi * r**3), rel=0.02)


def test_a_piece_through_itself_is_refused(tmp_path, capsys):
    """A ball with its top cap pushed down through its bottom: one piece crossing itself."""
    m = ball()
    v = m.vertices.copy()
    cap = v[:, 2] > 6.0
    v[cap, 2] -= 18.0
    raw(v, m.faces).export(tmp_path / "b.ply")
    refused(tmp_path, capsys, "folded", tmp_path / "b.ply", "intersects itself")


def test_a_few_self_intersecting_faces_are_re_patched(tmp_path):
    """One vertex of a ball pulled through to the far side: its fan crosses the surface there."""
    m = ball()
    v = m.vertices.copy()
    i = int(np.argmax(v[:, 0]))
    v[i] *= -1.2
    raw(v, m.faces).export(tmp_path / "b.ply")
    outer = repaired(tmp_path, "dent", tmp_path / "b.ply", "self-intersecting faces re-patched locally")
    assert outer.volume == pytest.approx(ball().volume, rel=0.01)


def test_duplicate_and_degenerate_triangles_are_removed(tmp_path):
    m = ball()
    raw(m.vertices, np.vstack([m.faces, m.faces[:10], [[0, 0, 1], [2, 3, 3]]])).export(tmp_path / "b.ply")
    repaired(tmp_path, "dup", tmp_path / "b.ply", "removed 2 degenerate triangles", "and 10 duplicate triangles")


def test_stray_fragments_are_removed(tmp_path):
    trimesh.util.concatenate([ball(), ball(1.0, (40.0, 0.0, 0.0))]).export(tmp_path / "b.ply")
    outer = repaired(tmp_path, "frag", tmp_path / "b.ply", "removed 1 stray fragments")
    assert outer.body_count == 1


def test_metres_as_mm_and_mm_as_metres(tmp_path, capsys):
    ball(0.01).export(tmp_path / "m.ply")  # a 20 mm bone written in metres, declared mm
    refused(tmp_path, capsys, "tiny", tmp_path / "m.ply", "0.02 mm across", "metres read as mm", "units to m")
    ball(10.0).export(tmp_path / "mm.ply")  # a 20 mm bone in mm, declared metres: 20 m
    refused(tmp_path, capsys, "huge", tmp_path / "mm.ply", "2e+04 mm across", "mm read as metres", units="m")


def test_a_bone_too_thin_for_its_cortex(tmp_path, capsys):
    trimesh.creation.box([30.0, 30.0, 1.0]).export(tmp_path / "b.ply")
    refused(tmp_path, capsys, "plate", tmp_path / "b.ply", "cannot offset the outer surface inward by 0.8 mm")


def run_two_bones(tmp_path, bones, target, config=""):
    """A bone sheet of two vertebrae ``{name: mesh}`` through snakemake to each one's ``target`` (a path
    under results/BONE/); the completed process."""
    rows = []
    for name, mesh in bones.items():
        mesh.export(tmp_path / f"{name}.ply")
        rows.append(f"{name}\tvertebra\t{tmp_path / f'{name}.ply'}\tmm\n")
    (tmp_path / "bones.tsv").write_text("name\ttype\tpath\tunits\n" + "".join(rows))
    (tmp_path / "c.yaml").write_text(f"bone_sheet: {tmp_path / 'bones.tsv'}\n{config}")
    targets = [f"results/{b}/{target}" for b in bones]
    return snakemake(tmp_path, *targets, "--configfile", tmp_path / "c.yaml", "--cores", 2, cwd=tmp_path)


@pytest.mark.workflow
def test_a_broken_bone_fails_alone_in_the_workflow(tmp_path):
    """A bone sheet with a good and a holed bone: the good one is prepared, the broken one's log and the
    run's output give the one-line reason, and nothing of it is left behind."""
    good, holed = ball(6.0), ball(6.0)
    holed.update_faces(np.arange(len(holed.faces)) > 20)
    res = run_two_bones(tmp_path, {"good": good, "holed": holed}, "work/shape.json")
    assert res.returncode != 0
    assert (tmp_path / "results/good/work/shape.json").exists()
    assert not (tmp_path / "results/holed").exists() or not any((tmp_path / "results/holed").rglob("*.ply"))
    line = "holed: outer surface is not closed: 21 boundary edges (holes)"
    assert line in (tmp_path / "logs/holed/prepare.log").read_text()
    assert line in res.stdout + res.stderr


def test_a_bone_over_the_memory_budget_is_refused_naming_what_to_change():
    from bonepipe.resources.model import check_mem_budget

    check_mem_budget("T9", 9000, 12000)
    check_mem_budget("T9", 90000, 0)  # no budget known: no check
    with pytest.raises(ValueError, match=r"^scapula_L: its largest job needs an estimated 15,200 MB, over the memory"):
        check_mem_budget("scapula_L", 15200, 12000)


@pytest.mark.workflow
def test_a_bone_over_the_memory_budget_fails_alone_before_its_field(tmp_path):
    """mem_budget_mb between a small and a large bone's largest estimate: the large one stops at its field
    job with the estimate and the budget in its log and the run's output; the small one goes on."""
    bones = {"small": ball(3.0), "large": ball(25.0)}
    res = run_two_bones(tmp_path, bones, "work/iso.ply", f"mem_budget_mb: {BUDGET_MB}\n")
    assert res.returncode != 0
    assert (tmp_path / "results/small/work/iso.ply").exists()
    assert not (tmp_path / "results/large/work/field.npz").exists()
    line = "large: its largest job needs an estimated"
    log = (tmp_path / "logs/large/field.log").read_text()
    assert line in log and f"over the memory budget of {BUDGET_MB:,} MB" in log, log
    assert line in res.stdout + res.stderr
