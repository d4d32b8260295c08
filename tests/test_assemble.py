"""Stage assemble (bonepipe.stages.assemble): cortical, trabecular, bone and marrow (Eq. 3)."""

import numpy as np
import pytest

from bonepipe.mesh.convert import to_manifold
from bonepipe.mesh.measure import component_volumes_areas
from bonepipe.mesh.topology import face_components, is_closed_oriented, surface_stats
from bonepipe.stages.assemble import assemble_bone


def test_assembly_volumes_add_up(egg_assembled):
    outer, inner, m, info = egg_assembled
    for name in ("cortical", "trabecular", "bone", "marrow"):
        assert m[name].is_watertight, name
    v = {k: m[k].volume for k in m}
    assert v["cortical"] == pytest.approx(outer.volume - inner.volume, rel=1e-6)
    assert v["trabecular"] + v["marrow"] == pytest.approx(inner.volume, rel=1e-6)
    assert v["bone"] == pytest.approx(v["cortical"] + v["trabecular"], rel=1e-6)
    assert info["bone"]["solid_pieces"] == 1  # trabeculae fused to the cortex
    # the bone's measures, put together from its two parts, are those of the joined surface
    whole = surface_stats(m["bone"])
    for key, value in whole.items():
        assert info["bone"][key] == pytest.approx(value, rel=1e-9), key
    outside = to_manifold(m["trabecular"]) - to_manifold(inner)
    assert outside.volume() < 1e-4  # float32 round-off only


def test_assembly_in_a_band_equals_whole_booleans(egg_pipeline, egg_assembled):
    # the egg's surfaces are small: force the band path and compare with the whole Booleans
    outer, inner, _, _, thinned, _ = egg_pipeline
    _, _, whole, whole_info = egg_assembled
    assert whole_info["boolean"]["path"] != "band"
    band, info = assemble_bone(outer, inner, thinned, band_min_faces=0, bone="egg")
    assert info["boolean"]["path"] == "band"
    for name in ("trabecular", "marrow", "bone"):
        assert is_closed_oriented(band[name]), name
        assert len(band[name].faces) == len(whole[name].faces), name
        assert band[name].volume == pytest.approx(whole[name].volume, rel=1e-7), name
        assert band[name].area == pytest.approx(whole[name].area, rel=1e-7), name
    assert abs(info["boolean"]["partition_error_mm3"]) < 1e-6 * inner.volume


def test_sink_receives_every_mesh_and_nothing_is_kept(egg_pipeline, egg_assembled, tmp_path):
    # the CLI writes each mesh as soon as it is final: the same meshes, none held in the result; the
    # bone as its two parts, written as the same file as the joined surface
    from bonepipe.io.mesh import MeshParts, save_mesh

    outer, inner, _, _, thinned, _ = egg_pipeline
    _, _, whole, whole_info = egg_assembled
    got = {}
    meshes, info = assemble_bone(
        outer, inner, thinned, band_min_faces=3_000_000, bone="egg", sink=lambda name, mesh: got.__setitem__(name, mesh)
    )
    assert meshes == {}
    assert sorted(got) == sorted(whole)
    assert isinstance(got["bone"], MeshParts)
    save_mesh(got["bone"], tmp_path / "parts.ply")
    save_mesh(whole["bone"], tmp_path / "joined.ply")
    assert (tmp_path / "parts.ply").read_bytes() == (tmp_path / "joined.ply").read_bytes()
    got["bone"] = got["bone"].to_trimesh()
    for name, mesh in got.items():
        assert len(mesh.faces) == len(whole[name].faces), name
        assert mesh.volume == pytest.approx(whole[name].volume, rel=1e-12), name
    assert info["bone"] == whole_info["bone"]


def test_dropped_slivers_are_counted_in_the_partition_check(egg_pipeline, egg_assembled):
    # pieces under min_sliver_mm3 are dropped; the check that trabecular + marrow = inner adds
    # their volume back (at a small scale a bone's many slivers sum to more than its tolerance)
    outer, inner, _, _, thinned, _ = egg_pipeline
    _, _, whole, whole_info = egg_assembled
    labels = face_components(whole["trabecular"].faces, len(whole["trabecular"].vertices))
    volumes, _ = component_volumes_areas(whole["trabecular"], labels, int(labels.max()) + 1)
    assert len(volumes) >= 2
    limit = float(np.sort(np.abs(volumes))[-2]) * 1.01  # all but the largest piece go
    _, info = assemble_bone(outer, inner, thinned, band_min_faces=3_000_000, bone="egg", min_sliver_mm3=limit)
    # the pieces of the default build but its largest, and the round-off slivers that build dropped
    assert info["trabecular"]["slivers_dropped"] == len(volumes) - 1 + whole_info["trabecular"]["slivers_dropped"]
    dropped = info["trabecular"]["slivers_volume_mm3"]
    removed = whole["trabecular"].volume - info["trabecular"]["volume_mm3"]
    assert dropped == pytest.approx(removed + whole_info["trabecular"]["slivers_volume_mm3"], rel=1e-9)
    assert dropped > 1e-6 * inner.volume  # more than the check's tolerance: it passes only with them
    assert abs(info["boolean"]["partition_error_mm3"]) < 1e-6 * inner.volume
