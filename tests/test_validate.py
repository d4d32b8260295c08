"""Stage validate (bonepipe.stages.validate), the mesh morphometry (bonepipe.morphometry.mesh)
and the exact box masks and measures it uses (bonepipe.mesh.rasterize)."""

import json

import numpy as np
import pytest
from manifold3d import Manifold

from bonepipe.mesh.convert import from_manifold, to_manifold
from bonepipe.mesh.measure import longest_edge
from bonepipe.mesh.rasterize import (
    ColumnIndex,
    box_mask,
    box_measures,
    column_faces,
    crop_mesh,
    crop_to_boxes,
)
from bonepipe.morphometry.mesh import (
    label_morphometry,
    mesh_morphometry,
    subvolume_centres,
    subvolume_connectivity,
    subvolume_morphometry,
)
from bonepipe.stages.validate import measure_bone
from bonepipe.stages.voxelize import voxelize_bone


# ---------------------------------------------------------------- exact mesh metrics
def test_mesh_morphometry_analytic():
    inner = from_manifold(Manifold.cube([10, 10, 10], center=True))
    torus_like = Manifold.cube([4, 4, 1], center=True) - Manifold.cube([2, 2, 2], center=True)  # a square ring
    trab = from_manifold(torus_like)
    marrow = from_manifold(to_manifold(inner) - torus_like)
    m = mesh_morphometry(inner, trab, marrow)
    assert m["TV"] == pytest.approx(1000)
    assert m["BV"] == pytest.approx(12)
    assert m["BV/TV"] == pytest.approx(1.2)
    area = 2 * 12 + 4 * 4 * 1 + 4 * 2 * 1
    assert m["BS"] == pytest.approx(area)
    assert m["BS/BV"] == pytest.approx(area / 12)
    assert m["genus"] == 1
    assert m["Conn.D"] == pytest.approx(1 / 1000)
    assert m["Conn.D_genus_per_BV"] == pytest.approx(1 / 12)


def test_mesh_morphometry_takes_known_stats_only_where_they_fit():
    # assemble's recorded measures stand in for a surface with the same vertex and face counts;
    # a surface they do not fit (another mesh under that name) is measured
    from bonepipe.mesh.topology import surface_stats

    inner = from_manifold(Manifold.cube([10, 10, 10], center=True))
    ring = Manifold.cube([4, 4, 1], center=True) - Manifold.cube([2, 2, 2], center=True)
    trab, marrow = from_manifold(ring), from_manifold(to_manifold(inner) - ring)
    measured = mesh_morphometry(inner, trab, marrow)
    known = {"trabecular": surface_stats(trab), "marrow": surface_stats(marrow)}
    assert mesh_morphometry(inner, trab, marrow, known) == measured
    wrong = {"trabecular": dict(known["trabecular"], volume_mm3=99.0), "marrow": known["marrow"]}
    assert mesh_morphometry(inner, trab, marrow, wrong)["BV"] == 99.0
    other = {"trabecular": dict(known["trabecular"], n_faces=1, volume_mm3=99.0), "marrow": known["marrow"]}
    assert mesh_morphometry(inner, trab, marrow, other) == measured


def test_bs_excludes_the_fused_interface():
    inner = from_manifold(Manifold.cube([10, 10, 10], center=True))
    slab = Manifold.cube([10, 10, 1], center=True)  # spans the TV wall to wall
    trab = from_manifold(slab)
    marrow = from_manifold(to_manifold(inner) - slab)
    m = mesh_morphometry(inner, trab, marrow)
    assert m["BS"] == pytest.approx(200.0)  # two faces of 10 x 10; the four cut sides are cortex


# ---------------------------------------------------------------- boxes (columns)
@pytest.mark.parametrize("lo", [(-1.0, -2.5, 0.3), (-4.0, -4.0, -4.0), (1.5, 1.2, -0.7)])
def test_box_measures_equal_the_boolean(lo):
    # a cube partly outside (first, last) or wholly around (middle) a polyhedral sphere: the
    # column integrals give the Boolean's volume, inner area and wall area exactly (to the
    # float32 round-off of manifold3d's output)
    ball = Manifold.sphere(2.0, 64)
    mesh = from_manifold(ball)
    edge = 8.0 if lo[0] == -4.0 else 2.0
    piece = from_manifold(ball ^ Manifold.cube([edge] * 3).translate(lo))
    got = box_measures(mesh, lo, edge)
    assert got["volume_mm3"] == pytest.approx(piece.volume, rel=1e-6)
    assert got["surface_mm2"] + got["walls_mm2"] == pytest.approx(piece.area, rel=1e-6)
    on_walls = 0.0
    for d in range(3):
        for w in (lo[d], lo[d] + edge):
            on = np.all(np.abs(piece.triangles[:, :, d] - w) < 1e-6, axis=1)
            on_walls += piece.area_faces[on].sum()
    assert got["walls_mm2"] == pytest.approx(on_walls, rel=1e-6, abs=1e-9)


def test_box_mask_is_exact_point_in_polyhedron():
    # convex polyhedron: a voxel centre is inside iff it is behind every face plane
    mesh = from_manifold(Manifold.sphere(1.0, 24))
    lo, n, h = np.array([-0.55, -1.2, -0.9]), 60, 0.025
    mask = box_mask(mesh, lo, n, h)
    g = lo + h * (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1) + 0.5)
    normals = mesh.face_normals
    offsets = (normals * mesh.triangles[:, 0]).sum(1)
    inside = np.all(g.reshape(-1, 3) @ normals.T < offsets, axis=1).reshape(n, n, n)
    assert mask.any() and (~mask).any()
    assert np.array_equal(mask, inside)


def test_one_pass_for_many_boxes_gives_each_box_what_the_whole_surface_gives():
    # validate's cubes take their faces from one index cut from the trabecular surface once
    mesh = from_manifold(Manifold.sphere(1.0, 48) - Manifold.sphere(0.6, 32))
    rng = np.random.default_rng(5)
    los = rng.uniform(-1.2, 0.6, (5, 3))
    his = los + 0.5
    margin = longest_edge(mesh)
    for axes in ((0, 1, 2), (2,), [(0, 1, 2), (2,), (1,), (0, 2), (2,)]):
        index = ColumnIndex(mesh, los, his, axes, margin)
        assert 0 < len(index.faces) < len(mesh.faces)
        for k, (lo, hi) in enumerate(zip(los, his)):
            box_axes = axes if np.ndim(axes[0]) == 0 else axes[k]
            # the box itself, and a smaller box inside it
            for a, b in ((lo, hi), (lo + 0.1, hi - 0.15)):
                want = column_faces(mesh, a, b, box_axes, margin)
                for g, w in zip(index.columns(a, b, box_axes), want, strict=True):
                    assert np.array_equal(g[0], w[0]) and np.array_equal(g[1], w[1])
        # a box no indexed box holds, or a column not indexed, is refused
        with pytest.raises(ValueError, match="no indexed box holds"):
            index.columns(los[0] - 0.1, his[0])
    with pytest.raises(ValueError, match="along 0"):
        ColumnIndex(mesh, los, his, (2,), margin).columns(los[0], his[0], (0,))
    near, _ = crop_to_boxes(mesh, los, his)
    for lo, hi in zip(los, his):
        got, want = crop_mesh(near, lo, hi)[0], crop_mesh(mesh, lo, hi)[0]
        assert np.array_equal(got.vertices, want.vertices) and np.array_equal(got.faces, want.faces)


# ---------------------------------------------------------------- on the egg
def test_mesh_and_voxel_metrics_agree_at_fine_voxels(egg_assembled):
    # where both are exact: BV/TV within 2 %, BS/TV within 10 % (BoneJ's marching cubes on voxels
    # reads a little high; both count the bone cut by the cube walls, as BoneJ's padded stack does)
    _, inner, m, _ = egg_assembled
    centres = subvolume_centres(inner, 1.0, 2, seed=4)
    assert len(centres) >= 1
    subs = subvolume_morphometry(m["trabecular"], centres, 1.0, 0.02)
    for s in subs:
        assert s["BV/TV_%"] == pytest.approx(s["mesh_BV/TV_%"], rel=0.02)
        assert s["BS/TV_mm-1"] == pytest.approx(s["mesh_BS+walls/TV_mm-1"], rel=0.10)
        assert s["voxel_size_mm"] == 0.02


@pytest.fixture(scope="module")
def egg_labels(egg_assembled):
    outer, inner, m, _ = egg_assembled
    return voxelize_bone(outer, inner, m["trabecular"], voxel_size_mm=0.05)


def test_label_morphometry_matches_mesh_volume_fraction(egg_assembled, egg_labels):
    _, inner, m, _ = egg_assembled
    labels, _, _ = egg_labels
    vox = label_morphometry(labels, 0.05)
    mesh = mesh_morphometry(inner, m["trabecular"], m["marrow"])
    assert vox["BV/TV_%"] == pytest.approx(mesh["BV/TV"], rel=0.03)
    assert vox["Tb.Th_mm"] > 0 and vox["Tb.Sp_mm"] > vox["Tb.Th_mm"]


def test_measure_bone_reports_every_metric_with_units(egg_assembled):
    # the stage's entry point on the whole egg, without sample cubes and without the SDF:
    # the exact mesh metrics and the label metrics over the whole bone (0.1 mm labels, as the workflow's)
    outer, inner, m, _ = egg_assembled
    labels, _, info = voxelize_bone(outer, inner, m["trabecular"], voxel_size_mm=0.1)
    options = dict(
        bone="egg",
        bone_type="vertebra",
        sdf_rays=0,
        n_subvolumes=0,
        subvolume_mm=1.0,
        subvolume_voxel_mm=0.02,
        sample_mm=2.0,
        margin_mm=0.5,
        seed=4,
    )
    got = measure_bone(inner, m["trabecular"], m["marrow"], labels, 0.1, info, **options)
    exact = mesh_morphometry(inner, m["trabecular"], m["marrow"])
    for key in ("TV", "BV", "BS", "BV/TV", "BS/TV", "BS/BV", "Conn.D", "genus"):
        assert got[key] == exact[key], key
        assert key in got["units"], key
    assert got["bone"] == "egg" and got["bone_type"] == "vertebra"
    vox = label_morphometry(labels, 0.1)
    assert set(got["voxel"]) == {"0.1mm"}
    assert got["voxel"]["0.1mm"]["BV/TV_%"] == vox["BV/TV_%"] and got["voxel"]["0.1mm"]["Tb.Th_mm"] == vox["Tb.Th_mm"]
    vols = info["label_volumes_mm3"]
    assert got["label_BV/TV_%"] == pytest.approx(100 * vols["trabecular"] / (vols["trabecular"] + vols["marrow"]))
    assert "Tb.Th.SDF" not in got
    # the surfaces given as loaders (the CLI: one large surface held at a time): the same metrics
    lazy = measure_bone(inner, lambda: m["trabecular"], lambda: m["marrow"], labels, 0.1, info, **options)
    assert json.dumps(lazy) == json.dumps(got)


def test_further_connectivity_cubes_continue_the_sub_volumes_draw(egg_assembled):
    # the voxel Conn.D alone, in more cubes of the same draw: the same value as the full
    # morphometry gives in a cube, and the mean and its standard error over all the cubes
    outer, inner, m, _ = egg_assembled
    labels, _, info = voxelize_bone(outer, inner, m["trabecular"], voxel_size_mm=0.1)
    drawn = subvolume_centres(inner, 0.8, 4, seed=4)
    assert len(drawn) == 4
    full = subvolume_morphometry(m["trabecular"], drawn, 0.8, 0.02)
    alone = subvolume_connectivity(m["trabecular"], drawn, 0.8, 0.02)
    assert [c["centre_mm"] for c in alone] == [c["centre_mm"] for c in full]
    for a, f in zip(alone, full, strict=True):
        assert a["Euler"] == f["Euler"] and a["Conn"] == f["Conn"]
        assert a["Conn.D_mm-3"] == pytest.approx(f["Conn.D_mm-3"], rel=1e-12)
        assert a["BV/TV_%"] == pytest.approx(f["BV/TV_%"], rel=1e-12)
    options = dict(
        bone="egg", bone_type="vertebra", sdf_rays=0, n_subvolumes=1, subvolume_mm=0.8,
        subvolume_voxel_mm=0.02, sample_mm=0.8, margin_mm=0.5, seed=4,
    )  # fmt: skip
    one = measure_bone(inner, m["trabecular"], m["marrow"], labels, 0.1, info, **options)
    got = measure_bone(inner, m["trabecular"], m["marrow"], labels, 0.1, info, n_connectivity_cubes=4, **options)
    fine, extra = got["voxel"]["0.02mm"], got["voxel"]["0.02mm_connectivity_cubes"]
    assert [c["centre_mm"] for c in extra] == drawn[1:].tolist()
    assert got["voxel"]["0.02mm_subvolumes"] == one["voxel"]["0.02mm_subvolumes"]
    values = np.array([one["voxel"]["0.02mm"]["Conn.D_mm-3"]] + [c["Conn.D_mm-3"] for c in extra])
    assert fine["Conn.D_n_cubes"] == 4
    assert fine["Conn.D_mm-3"] == pytest.approx(values.mean(), rel=1e-12)
    assert fine["Conn.D_mm-3_se"] == pytest.approx(values.std(ddof=1) / 2.0, rel=1e-12)
    # the other metrics stay the sub-volumes'
    assert fine["Tb.Th_mm"] == one["voxel"]["0.02mm"]["Tb.Th_mm"]
    assert "Conn.D_n_cubes" not in one["voxel"]["0.02mm"]


def test_validation_lists_the_papers_connectivity_beside_the_standard_one():
    import pandas as pd

    from bonepipe.stages.validation import validate_against_targets

    morph = pd.DataFrame(
        {"bone": ["a", "b"], "bone_type": ["rib", "rib"], "Conn.D": [2.5, 3.5], "Conn.D_genus_per_BV": [10.0, 14.0]}
    )
    targets = {"rib": {"Conn.D": {"range": [2, 5], "source": "Odgaard and Gundersen 1993"}}}
    table, md = validate_against_targets(morph, targets)
    assert len(table) == 1 and bool(table["inside"].iloc[0])  # the paper's value is not a cell
    assert "1 of 1 cells inside" in md
    assert "| Conn.D as the paper's Table 1 (genus / BV) (mm^-3) | 12 | not a range |" in md
    # the cubes' voxel Conn.D carries its standard error, as a share of the mean
    morph["voxel0.02mm:Conn.D_mm-3"] = [4.0, 6.0]
    morph["voxel0.02mm:Conn.D_mm-3_se"] = [0.2, 0.2]
    md = validate_against_targets(morph, targets)[1]
    assert "| Conn.D in the 0.02 mm cubes (mm^-3) | 5 | not a range |" in md
    assert "cube-to-cube SE 4.0 % of the mean (per bone)" in md


def test_the_mean_of_cubes_carries_its_standard_error():
    from bonepipe.morphometry.mesh import mean_of_cubes

    cubes = [{"Tb.Th_mm": t, "centre_mm": [0, 0, 0], "flag": True} for t in (0.10, 0.12, 0.14, 0.16)]
    m = mean_of_cubes(cubes)
    assert m["Tb.Th_mm"] == pytest.approx(0.13) and m["n_cubes"] == 4
    assert m["Tb.Th_mm_se"] == pytest.approx(np.std([0.10, 0.12, 0.14, 0.16], ddof=1) / 2)
    assert "flag" not in m and "flag_se" not in m
    assert "Tb.Th_mm_se" not in mean_of_cubes(cubes[:1])  # one cube: no spread to tell
    assert mean_of_cubes([]) == {}


def test_cropping_to_boxes_keeps_the_faces_with_a_vertex_in_a_box_walls_included():
    """The compiled box test against numpy's comparisons, with vertices on the boxes' walls."""
    import trimesh

    from bonepipe.mesh.topology import any_corner, keep_faces

    mesh = trimesh.creation.icosphere(subdivisions=4, radius=3.0)
    v = np.asarray(mesh.vertices)
    los = np.array([[-1.0, -1.0, -3.0], v[7] - 0.5, [v[11, 0], -3.0, -3.0]])  # walls through vertices
    his = np.array([[1.0, 1.0, 3.0], v[7] + 0.5, [3.0, v[11, 1], v[11, 2]]])
    for k in range(1, len(los) + 1):
        inside = np.zeros(len(v), bool)
        for lo, hi in zip(los[:k], his[:k]):
            inside |= np.all((v >= lo) & (v <= hi), axis=1)
        want, want_index = keep_faces(mesh, any_corner(inside, mesh.faces))
        got, got_index = crop_to_boxes(mesh, los[:k], his[:k])
        assert np.array_equal(got.faces, want.faces) and np.array_equal(got.vertices, want.vertices)
        assert np.array_equal(got_index, want_index) and 0 < len(got.faces) < len(mesh.faces)
