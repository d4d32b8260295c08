"""Tests for bonepipe.phantom (procedural adult male chest; private helpers in bonepipe.phantom.anatomy)."""

from __future__ import annotations

import numpy as np
import pymeshlab
import pytest
import trimesh
from manifold3d import Manifold, Mesh

from bonepipe.phantom import BONE_NAMES, BONE_TYPES, bone_type, build_bone, build_torso
from bonepipe.phantom import anatomy as A

OFFSET_TYPES = ("rib", "vertebra", "clavicle", "sternum")


# ---------------------------------------------------------------- helpers
def self_intersecting_faces(vertices, faces) -> int:
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(vertices, float), np.asarray(faces, np.int32)))
    ms.compute_selection_by_self_intersections_per_face()
    return ms.current_mesh().selected_face_number()


def inward_offset(mesh: trimesh.Trimesh, d: float) -> trimesh.Trimesh:
    return trimesh.Trimesh(mesh.vertices - d * mesh.vertex_normals, mesh.faces, process=False, validate=False)


def to_manifold(mesh: trimesh.Trimesh) -> Manifold:
    m = Manifold(
        Mesh(vert_properties=np.asarray(mesh.vertices, np.float32), tri_verts=np.asarray(mesh.faces, np.uint32))
    )
    assert m.status().name == "NoError"
    return m


def expected_genus(name: str) -> int:
    return 1 if bone_type(name) == "vertebra" else 0


@pytest.fixture(scope="module")
def torso():
    return build_torso()


@pytest.fixture(scope="module")
def torso_quarter():
    return build_torso(scale=0.25)


# ---------------------------------------------------------------- names / API
def test_names_and_types():
    assert len(BONE_NAMES) == 46
    assert len(set(BONE_NAMES)) == 46
    expected = (
        [f"T{i}" for i in range(1, 13)]
        + [f"L{i}" for i in range(1, 6)]
        + [f"rib_L{i}" for i in range(1, 13)]
        + [f"rib_R{i}" for i in range(1, 13)]
        + ["sternum", "clavicle_L", "clavicle_R", "scapula_L", "scapula_R"]
    )
    assert list(BONE_NAMES) == expected
    assert set(BONE_TYPES) == set(BONE_NAMES)
    counts = {t: list(BONE_TYPES.values()).count(t) for t in set(BONE_TYPES.values())}
    assert counts == {"vertebra": 17, "rib": 24, "sternum": 1, "clavicle": 2, "scapula": 2}
    for n in BONE_NAMES:
        assert bone_type(n) == BONE_TYPES[n]


def test_unknown_bone_raises():
    with pytest.raises(ValueError, match="femur_L"):
        bone_type("femur_L")
    with pytest.raises(ValueError, match="T13"):
        build_bone("T13")


def test_build_torso_keys(torso):
    assert list(torso) == list(BONE_NAMES)
    assert all(isinstance(m, trimesh.Trimesh) for m in torso.values())


# ---------------------------------------------------------------- validity
@pytest.mark.parametrize("name", BONE_NAMES)
def test_mesh_valid(torso, name):
    m = torso[name]
    assert m.is_watertight
    assert m.is_winding_consistent
    assert m.volume > 0
    assert len(m.split(only_watertight=False)) == 1
    genus = (2 - m.euler_number) // 2
    assert genus == expected_genus(name)
    assert to_manifold(m).genus() == expected_genus(name)
    assert self_intersecting_faces(m.vertices, m.faces) == 0
    assert 2000 <= len(m.faces) <= 30000


@pytest.mark.parametrize("name", BONE_NAMES)
def test_inward_offset_quarter_mm(torso, name):
    """0.25 mm inward offset along vertex normals is valid (scale 1)."""
    m = torso[name]
    mo = inward_offset(m, 0.25)
    assert self_intersecting_faces(mo.vertices, mo.faces) == 0
    dv = m.volume - mo.volume
    assert dv == pytest.approx(m.area * 0.25, rel=0.10)


@pytest.mark.parametrize("name", BONE_NAMES)
def test_wall_thickness_proxy(torso, name):
    """Offsetting 1.25 mm inwards stays embedded: wall >= 2.5 mm and no
    convex radius of curvature below ~1.25 mm anywhere."""
    m = torso[name]
    mo = inward_offset(m, 1.25)
    assert self_intersecting_faces(mo.vertices, mo.faces) == 0
    assert mo.volume > 0


@pytest.mark.parametrize("name", BONE_NAMES)
def test_scale_quarter(torso, torso_quarter, name):
    m1, m = torso[name], torso_quarter[name]
    assert np.allclose(m.vertices, 0.25 * m1.vertices)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert self_intersecting_faces(m.vertices, m.faces) == 0
    mo = inward_offset(m, 0.25)
    if bone_type(name) in OFFSET_TYPES:
        # 0.25 mm at scale 0.25 == 1 mm at scale 1
        assert self_intersecting_faces(mo.vertices, mo.faces) == 0
        assert 0 < m.volume - mo.volume < m.area * 0.25


@pytest.mark.parametrize("name", BONE_NAMES)
def test_scale_per_axis(torso, name):
    """Height and girth apart: x, y, z scaled each by its own factor, and the 0.25 mm offset still valid
    at the most uneven scale the budget allows at this size (min^2/max = 0.225)."""
    scale = (0.3, 0.3, 0.4)
    m1, m = torso[name], build_bone(name, scale=scale)
    assert np.allclose(m.vertices, m1.vertices * np.array(scale))
    assert m.is_watertight and m.is_winding_consistent and m.volume == pytest.approx(m1.volume * 0.036)
    assert self_intersecting_faces(m.vertices, m.faces) == 0
    if bone_type(name) in OFFSET_TYPES:
        mo = inward_offset(m, 0.25)
        assert self_intersecting_faces(mo.vertices, mo.faces) == 0
        assert 0 < m.volume - mo.volume < m.area * 0.25


@pytest.mark.parametrize(
    "scale, message",
    [
        ((1.0, 1.0), "a number or three numbers"),
        ((1.0, -1.0, 1.0), "must be positive"),
        (float("nan"), "must be positive"),
        ("tall", "a number or three numbers"),
        (0.15, "too small or too uneven"),
        ((0.3, 0.3, 1.0), "too small or too uneven"),
    ],
)
def test_a_bad_scale_is_refused(scale, message):
    with pytest.raises(ValueError, match=message):
        build_bone("T1", scale=scale)


def test_scale_multiplies_about_origin():
    a = build_bone("rib_L5")
    b = build_bone("rib_L5", scale=2.0)
    assert np.allclose(b.vertices, 2.0 * a.vertices)
    assert np.array_equal(a.faces, b.faces)
    with pytest.raises(ValueError):
        build_bone("T1", scale=0.0)


def test_returned_meshes_are_independent():
    a = build_bone("T5")
    a.vertices[:] = 0.0
    b = build_bone("T5")
    assert np.ptp(b.vertices[:, 0]) > 10


# ---------------------------------------------------------------- contacts
def test_no_bones_touch(torso):
    names = list(torso)
    mans = {n: to_manifold(m) for n, m in torso.items()}
    checked = 0
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            ba, bb = torso[a].bounds, torso[b].bounds
            if np.any(ba[0] > bb[1] + 2.0) or np.any(bb[0] > ba[1] + 2.0):
                continue
            checked += 1
            assert (mans[a] ^ mans[b]).volume() == pytest.approx(0.0, abs=1e-6), (a, b)
            gap = mans[a].min_gap(mans[b], 2.0)
            assert gap >= 1.0, (a, b, gap)
    assert checked > 60


@pytest.mark.parametrize("k", range(1, 13))
def test_rib_starts_next_to_its_vertebra(torso, k):
    for side in "LR":
        rib, vert = to_manifold(torso[f"rib_{side}{k}"]), to_manifold(torso[f"T{k}"])
        gap = rib.min_gap(vert, 20.0)
        assert 1.0 <= gap <= 8.0, (k, side, gap)


@pytest.mark.parametrize("k", range(1, 8))
def test_true_ribs_end_near_sternum(torso, k):
    rib, st = to_manifold(torso[f"rib_L{k}"]), to_manifold(torso["sternum"])
    gap = rib.min_gap(st, 20.0)
    assert 1.0 <= gap <= 10.0


@pytest.mark.parametrize("k", range(1, 11))
def test_ribs_1_10_reach_the_front(torso, k):
    v = torso[f"rib_L{k}"].vertices
    st = torso["sternum"].vertices
    assert v[:, 1].max() > st[:, 1].min() - 25.0
    # and curve around: laterally beyond the spine, posteriorly behind the body
    assert v[:, 0].max() > 60.0 and v[:, 1].min() < -15.0


# ---------------------------------------------------------------- anatomy / sizes
def _local(name, v):
    c, R = A._spine_layout()[name]
    return (v - c) @ R


def test_vertebral_body_sizes(torso):
    lv = _local("L3", torso["L3"].vertices)
    width = np.ptp(lv[lv[:, 1] > 0, 0])  # anterior half = body only
    assert 40.0 <= width <= 55.0
    t1 = _local("T1", torso["T1"].vertices)
    assert 20.0 <= np.ptp(t1[t1[:, 1] > 0, 0]) <= 30.0
    l5 = _local("L5", torso["L5"].vertices)
    assert 45.0 <= np.ptp(l5[l5[:, 1] > 0, 0]) <= 55.0
    # widths grow caudally
    w = [np.ptp(_local(n, torso[n].vertices)[_local(n, torso[n].vertices)[:, 1] > 0, 0]) for n in A._VERTEBRAE]
    assert all(b >= a - 0.5 for a, b in zip(w, w[1:]))


def test_torso_height(torso):
    h = torso["T1"].vertices[:, 2].max() - torso["L5"].vertices[:, 2].min()
    assert 400.0 <= h <= 500.0


def test_spine_stacking_order(torso):
    zs = [torso[n].centroid[2] for n in A._VERTEBRAE]
    assert all(a > b for a, b in zip(zs, zs[1:]))
    for n in A._VERTEBRAE:
        assert abs(torso[n].centroid[0]) < 1.0  # midline


def test_rib_lengths():
    lengths = {k: A._rib_centerline(k)[2] for k in range(1, 13)}
    assert 200.0 <= lengths[7] <= 300.0
    assert 120.0 <= lengths[1] <= 170.0
    assert max(lengths, key=lengths.get) in (6, 7, 8)
    assert lengths[12] < lengths[11] < lengths[10]
    assert lengths[1] < lengths[2] < lengths[3] < lengths[4]


def test_rib_cross_section(torso):
    """Mid-shaft of rib 6: height 10-15 mm, thickness 5-8 mm."""
    C, s, L, _ = A._rib_centerline(6)
    i = np.argmin(np.abs(s - 0.5 * L))
    t = A._unit(C[i + 1] - C[i - 1])
    v = torso["rib_L6"].vertices
    near = v[np.abs((v - C[i]) @ t) < 1.0]
    near = near[np.linalg.norm(near - C[i], axis=1) < 15.0]
    d = near - C[i]
    d -= np.outer(d @ t, t)
    ext = np.linalg.svd(d - d.mean(0), full_matrices=False)[1]
    # extents along principal directions via projections
    _, _, vt = np.linalg.svd(d - d.mean(0), full_matrices=False)
    h = np.ptp(d @ vt[0])
    w = np.ptp(d @ vt[1])
    assert 10.0 <= h <= 15.0
    assert 5.0 <= w <= 8.0
    assert ext[0] > 0


def test_clavicle_length(torso):
    for side in "LR":
        v = torso[f"clavicle_{side}"].vertices
        hull = np.asarray(trimesh.convex.convex_hull(v).vertices)
        d = np.linalg.norm(hull[:, None] - hull[None], axis=2).max()
        assert 130.0 <= d <= 170.0


def test_sternum_and_scapula_sizes(torso):
    st = torso["sternum"]
    assert 170.0 <= np.ptp(st.vertices[:, 2]) / np.cos(A._STERNUM_TILT) <= 200.0
    assert abs(st.centroid[0]) < 1.0 and st.bounds[0, 1] > 40.0  # anterior midline
    sc = torso["scapula_L"]
    assert 150.0 <= np.ptp(sc.vertices[:, 2]) <= 185.0
    o, R = A._scapula_frame()
    u = (sc.vertices - o) @ R[:, 0]
    assert 95.0 <= np.ptp(u) <= 135.0


def test_layout(torso):
    # left bones at +x, right at -x
    for n, m in torso.items():
        if n.startswith("rib_L") or n.endswith("_L"):
            assert m.centroid[0] > 20.0, n
        if n.startswith("rib_R") or n.endswith("_R"):
            assert m.centroid[0] < -20.0, n
    # scapulae on the back over ribs 2-7
    sc = torso["scapula_L"]
    z2 = torso["rib_L2"].bounds[1, 2]
    z8 = torso["rib_L8"].bounds[0, 2]
    assert z8 < sc.bounds[0, 2] and sc.bounds[1, 2] < z2 + 60.0
    assert sc.centroid[1] < torso["T6"].centroid[1]
    # clavicles above the first ribs, from the manubrium to the acromion
    cl = torso["clavicle_L"].vertices
    med = cl[np.argmin(cl[:, 0])]
    lat = cl[np.argmax(cl[:, 0])]
    assert med[1] > 40.0 and lat[0] > 120.0
    assert torso["clavicle_L"].centroid[2] > torso["rib_L1"].centroid[2]


# ---------------------------------------------------------------- symmetry / determinism / speed
@pytest.mark.parametrize(
    "pair",
    [(f"rib_L{k}", f"rib_R{k}") for k in range(1, 13)] + [("clavicle_L", "clavicle_R"), ("scapula_L", "scapula_R")],
)
def test_mirror(torso, pair):
    l, r = torso[pair[0]], torso[pair[1]]
    mv = l.vertices * np.array([-1.0, 1.0, 1.0])
    assert np.allclose(mv, r.vertices)
    assert np.array_equal(l.faces[:, ::-1], r.faces)
    assert r.volume == pytest.approx(l.volume) and r.volume > 0


def test_midline_bones_symmetric(torso):
    for n in ("sternum", "T6", "L3"):
        b = torso[n].bounds
        assert b[0, 0] == pytest.approx(-b[1, 0], abs=0.5)


@pytest.mark.slow
def test_deterministic():
    # (its speed is not asserted here: a timed test fails on a loaded machine)
    ref = {n: build_bone(n) for n in BONE_NAMES}
    A._build_unscaled.cache_clear()
    again = build_torso()
    for n in BONE_NAMES:
        assert np.array_equal(ref[n].vertices, again[n].vertices), n
        assert np.array_equal(ref[n].faces, again[n].faces), n
