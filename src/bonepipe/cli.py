"""Command-line entry points the Snakemake rules call (``bonepipe STAGE ...``).

Each subcommand reads its inputs, calls one pure stage function and writes
its outputs atomically. Problems with a bone's data end the command with a
one-line error naming the bone (exit status 1), never a half-written output.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
import traceback

import numpy as np

from . import meshutil

log = logging.getLogger("bonepipe")


def _progress(label: str):
    state = {"t": 0.0}

    def report(done: int, total: int) -> None:
        now = time.time()
        if done == total or now - state["t"] > 10:
            state["t"] = now
            log.info("%s: %d/%d blocks (%.0f %%)", label, done, total, 100.0 * done / max(total, 1))

    return report


def cmd_torso(a) -> None:
    from .anatomy import build_bone

    mesh = build_bone(a.bone, scale=a.scale)
    meshutil.save_mesh(mesh, a.out)
    log.info("built-in %s: %d triangles, %.0f mm3", a.bone, len(mesh.faces), meshutil.mesh_volume(mesh))


def cmd_prepare(a) -> None:
    from .prepare import inner_cortical_surface, prepare_bone

    mesh = meshutil.load_mesh(a.mesh, a.units)
    outer, inner, info = prepare_bone(mesh, a.thickness_mm, a.bone)
    anchor = inner_cortical_surface(outer, a.thickness_mm / 2.0, a.bone)
    info["anchor_depth_mm"] = a.thickness_mm / 2.0
    meshutil.save_mesh(outer, a.outer)
    meshutil.save_mesh(inner, a.inner)
    meshutil.save_mesh(anchor, a.anchor)
    meshutil.write_json(info, a.info)
    log.info("prepare: outer %.0f mm3, inner %.0f mm3, shell/(area x t) = %.3f",
             info["outer"]["volume_mm3"], info["inner"]["volume_mm3"], info["shell_volume_over_area_thickness"])


def cmd_field(a) -> None:
    from .field import OUTSIDE_VALUE, bone_seed, generate_field, iso_level

    inner = meshutil.load_mesh(a.inner)
    seed = bone_seed(a.seed, a.bone)
    f = generate_field(
        inner, seed, n_waves=a.n_waves, wavelength_mm=a.wavelength_mm, spectral_width=a.spectral_width,
        cone_half_angle_deg=a.cone_deg, samples_per_mm=a.samples_per_mm, buffer_mm=a.buffer_mm,
        restrict_to_bone=not a.full_box, threads=a.threads, progress=_progress("field"),
    )
    xi = iso_level(a.volume_fraction)
    _save_npz(a.out, G=f["G"], origin_mm=f["origin_mm"], spacing_mm=f["spacing_mm"], level=xi)
    _save_npz(a.waves, q=f["q"], theta=f["theta"], level=xi, seed=seed, volume_fraction=a.volume_fraction)
    inside = f["G"][f["G"] != OUTSIDE_VALUE]
    log.info("field: grid %s, %.0f %% evaluated, mean %.4f var %.4f, xi = %.4f (D = %.3f)",
             f["G"].shape, 100 * f["evaluated_fraction"], inside.mean(), inside.var(), xi, a.volume_fraction)


def _save_npz(path, **arrays) -> None:
    import os
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def cmd_iso(a) -> None:
    from .iso import extract_isosurface, padded_grid

    with np.load(a.field) as f:
        G, spacing, level = f["G"], float(f["spacing_mm"]), float(f["level"])
        origin = np.asarray(f["origin_mm"], float) - spacing
    # the grid held once: padded in Fortran order (what VTK reads without a copy), the loaded one dropped
    padded = padded_grid(G)
    del G
    mesh = extract_isosurface(padded, origin, spacing, level, pad=False)
    del padded
    meshutil.save_mesh(mesh, a.out)
    log.info("iso: %d triangles, %.1f mm3", len(mesh.faces), meshutil.mesh_volume(mesh))


def cmd_clip(a) -> None:
    from .clip import clip_to_bone

    solid = meshutil.load_mesh(a.iso)
    anchor = meshutil.load_mesh(a.anchor)
    mesh, flags, info = clip_to_bone(solid, anchor, a.bone)
    meshutil.save_mesh_with_flags(mesh, flags, a.out)
    meshutil.write_json(info, a.info)


def cmd_repair(a) -> None:
    from .repair import repair_mesh

    mesh, flags = meshutil.load_mesh_with_flags(a.mesh)
    out, flags, report = repair_mesh(mesh, flags, a.bone)
    meshutil.save_mesh_with_flags(out, flags, a.out)
    meshutil.write_json(report, a.info)
    log.info("repair: genus %d, Euler characteristic %d", report["genus"], report["euler_characteristic"])


def cmd_thin(a) -> None:
    from .repair import repair_mesh
    from .thin import thin_trabecular

    mesh, flags = meshutil.load_mesh_with_flags(a.mesh)
    anchor = meshutil.load_mesh(a.anchor)
    with np.load(a.waves) as w:
        q, theta, level = w["q"], w["theta"], float(w["level"])
    out, info = thin_trabecular(
        mesh, flags, anchor, q, theta, level, a.target_mm, a.mode, a.keep_fraction,
        a.rays, a.cone_deg, a.spacing_mm, a.bone, progress=_progress("thin"), threads=a.threads,
    )
    # float32 coordinates (assemble's Booleans compute in float32 anyway): a quarter less disk,
    # and assemble uses the array as it is instead of rounding a copy
    out.vertices = out.vertices.astype(np.float32).astype(np.float64)
    # marching cubes of a padded grid is closed, oriented and free of self-intersections by
    # construction (every triangle lies in its own grid cell), so the repair is run again only
    # if the check finds otherwise (documented fallback, logged)
    if info["closed_oriented"]:
        info["repair"] = {"repaired": False, "note": "closed and oriented as extracted"}
        # one connected component (the largest was kept)
        info.update(meshutil.surface_stats(out, np.zeros(len(out.faces), np.int64)))
    else:
        log.warning("thin: the extracted surface is not a closed, oriented 2-manifold; repairing it")
        out, _, info["repair"] = repair_mesh(out, None, a.bone)
        info.update(meshutil.surface_stats(out))
    log.info("thin: %d faces, genus %d, %.1f mm3", info["n_faces"], info["genus"], info["volume_mm3"])
    meshutil.save_mesh(out, a.out)
    meshutil.write_json(info, a.info)


def cmd_assemble(a) -> None:
    from .assemble import assemble_bone

    outer, inner = meshutil.load_mesh(a.outer), meshutil.load_mesh(a.inner)
    anchored = meshutil.load_mesh(a.thinned)
    paths = {"cortical": a.cortical, "trabecular": a.trabecular, "marrow": a.marrow, "bone": a.bone_mesh}
    # each mesh is written as soon as it is final (not all held at once); the info file last, so
    # a crash leaves the job incomplete for snakemake
    _, info = assemble_bone(outer, inner, anchored, a.bone, sink=lambda name, mesh: meshutil.save_mesh(mesh, paths[name]))
    meshutil.write_json(info, a.info)


def cmd_voxelize(a) -> None:
    from .voxelize import label_volumes_mm3, save_labels_nifti, voxelize_labels

    outer, inner = meshutil.load_mesh(a.outer), meshutil.load_mesh(a.inner)
    trab = meshutil.load_mesh(a.trabecular)
    labels, origin = voxelize_labels(outer, inner, trab, a.voxel_size_mm, progress=_progress("voxelize"))
    vols = label_volumes_mm3(labels, a.voxel_size_mm)
    save_labels_nifti(labels, origin, a.voxel_size_mm, a.out)
    meshutil.write_json({"voxel_size_mm": a.voxel_size_mm, "shape": list(labels.shape),
                         "origin_mm_las": origin.tolist(), "label_volumes_mm3": vols}, a.info)
    log.info("voxelize: %s voxels; volumes %s", labels.shape, {k: round(v, 1) for k, v in vols.items()})


def cmd_validate(a) -> None:
    import nibabel as nib

    from .validate import (METRIC_UNITS, cube_boxes, label_cube_morphometry, label_morphometry, mean_of_cubes,
                           mesh_morphometry, sdf_length_stats, subvolume_centres, subvolume_morphometry)

    inner = meshutil.load_mesh(a.inner)
    trab = meshutil.load_mesh(a.trabecular)
    marrow = meshutil.load_mesh(a.marrow)
    voxel_info = meshutil.read_json(a.voxel_info)
    m = mesh_morphometry(inner, trab, marrow)
    log.info("validate: exact mesh metrics done")
    # sample cubes, drawn from the seed, wholly inside the inner surface: the SDF and the label
    # metrics are measured there (cost independent of the bone's size); none -> whole bone
    centres = (subvolume_centres(inner, a.subvolume_mm, a.n_subvolumes, seed=a.seed)
               if a.n_subvolumes > 0 else np.zeros((0, 3)))
    cubes = cube_boxes(centres, a.sample_mm) if len(centres) else None
    where = f"{len(centres)} cube(s) of {a.sample_mm:g} mm" if cubes else "the whole bone"
    if a.sdf_rays > 0:
        t = time.time()
        th = sdf_length_stats(trab, a.sdf_rays, cubes=cubes)
        sp = sdf_length_stats(marrow, a.sdf_rays, cubes=cubes)
        m.update({"Tb.Th.SDF": th["mean"], "Tb.Th.SDF.SD": th["sd"], "Tb.Sp.SDF": sp["mean"], "Tb.Sp.SDF.SD": sp["sd"]})
        m["Tb.Th.SDF_hist"] = {"area_mm2": th["hist_area_mm2"], "edges_mm": th["hist_edges_mm"]}
        m["Tb.Sp.SDF_hist"] = {"area_mm2": sp["hist_area_mm2"], "edges_mm": sp["hist_edges_mm"]}
        log.info("validate: SDF on %s (%d + %d vertices) in %.1f s", where, th["n_vertices"], sp["n_vertices"],
                 time.time() - t)
    img = nib.load(a.labels)
    voxel_mm = float(img.header.get_zooms()[0])
    labels = np.asarray(img.dataobj)
    t = time.time()
    key = f"{voxel_mm:g}mm"
    vois = (label_cube_morphometry(labels, voxel_info["origin_mm_las"], voxel_mm, centres, a.sample_mm)
            if cubes else [])
    label_where = where
    if vois:
        m["voxel"] = {key: mean_of_cubes(vois), f"{key}_cubes": vois}
    else:  # no sample cube, or none holding both bone and marrow: the whole label volume
        label_where = "the whole bone"
        m["voxel"] = {key: label_morphometry(labels, voxel_mm)}
    del labels
    log.info("validate: voxel morphometry at %.3g mm on %s in %.1f s", voxel_mm, label_where, time.time() - t)
    if len(centres):
        t = time.time()
        subs = subvolume_morphometry(trab, centres, a.subvolume_mm, a.subvolume_voxel_mm)
        m["voxel"][f"{a.subvolume_voxel_mm:g}mm_subvolumes"] = subs
        if subs:
            m["voxel"][f"{a.subvolume_voxel_mm:g}mm"] = mean_of_cubes(subs)
        log.info("validate: %d sub-volume(s) of %.2f mm at %.3g mm in %.1f s", len(subs), a.subvolume_mm,
                 a.subvolume_voxel_mm, time.time() - t)
    vols = voxel_info["label_volumes_mm3"]
    if vols["trabecular"] + vols["marrow"] > 0:
        m["label_BV/TV_%"] = 100.0 * vols["trabecular"] / (vols["trabecular"] + vols["marrow"])
    m["label_volumes_mm3"] = vols
    m["bone"] = a.bone
    m["bone_type"] = a.bone_type
    m["units"] = {k: v for k, v in METRIC_UNITS.items() if k in m}
    m["method"] = {
        "TV/BV/BS": "exact mesh volumes and areas (BS = bone-marrow interface)",
        "Conn.D": "(1 - chi) / TV, chi = Euler characteristic of the trabecular solid (exact, mesh)",
        "Conn.D_genus_per_BV": "reference paper Table 1: genus / BV",
        "Tb.Th.SDF/Tb.Sp.SDF": f"area-weighted mean shape diameter function ({a.sdf_rays} rays, 120 deg) on the "
                               f"trabecular / marrow surface, over {where}",
        "voxel": f"BoneJ-equivalent voxel morphometry (bonepipe.voxel_morphometry): the label volume at its "
                 f"voxel size over {label_where} (TV = labels 2 and 3 there); cubic sub-volumes of "
                 f"{a.subvolume_mm:g} mm voxelized from the mesh at {a.subvolume_voxel_mm:g} mm",
        "label_BV/TV_%": "whole bone, label voxel counts",
    }
    meshutil.write_json(m, a.out)
    log.info("validate: BV/TV %.1f %%, BS/TV %.2f, BS/BV %.1f, Conn.D %.2f",
             m["BV/TV"], m["BS/TV"], m["BS/BV"], m["Conn.D"])


def cmd_aggregate(a) -> None:
    import pandas as pd

    rows = []
    for path in a.metrics:
        m = meshutil.read_json(path)
        row = {k: v for k, v in m.items() if not isinstance(v, (dict, list))}
        for method, values in m.get("voxel", {}).items():
            if isinstance(values, dict):
                row.update({f"voxel{method}:{k}": v for k, v in values.items() if isinstance(v, (int, float))})
        rows.append(row)
    df = pd.DataFrame(rows)
    cols = ["bone"] + [c for c in df.columns if c != "bone"]
    df[cols].to_csv(a.out, index=False)
    log.info("aggregate: %d bones -> %s", len(df), a.out)


def cmd_validation(a) -> None:
    import pandas as pd
    import yaml

    from .literature import validation_markdown, validation_table

    table = validation_table(pd.read_csv(a.morphometry), yaml.safe_load(open(a.targets)))
    table.to_csv(a.csv, index=False)
    from pathlib import Path

    Path(a.md).write_text(validation_markdown(table) + "\n")
    log.info("validation: %d of %d cells inside the empirical ranges", int(table["inside"].sum()), len(table))


def cmd_render(a) -> None:
    from .render import render_cutaway, render_thickness_closeup

    # one whole trabecular or marrow surface in memory at a time
    render_thickness_closeup(meshutil.load_mesh(a.trabecular), a.thickness, box_mm=a.closeup_mm)
    render_cutaway(meshutil.load_mesh(a.cortical), lambda: meshutil.load_mesh(a.trabecular),
                   lambda: meshutil.load_mesh(a.marrow), a.cutaway)


def cmd_figures(a) -> None:
    import pandas as pd
    import yaml
    from pathlib import Path

    from .render import plot_benchmarks, plot_length_histograms, render_torso

    metrics = [meshutil.read_json(p) for p in a.metrics]
    plot_length_histograms(metrics, yaml.safe_load(open(a.targets)), a.histograms)
    render_torso({Path(p).parent.name: p for p in a.trabecular}, a.torso)
    plot_benchmarks(pd.read_csv(a.benchmarks), a.benchmark_plot)


def cmd_benchmarks(a) -> None:
    import pandas as pd
    from pathlib import Path

    from .resources import _MODEL, estimate_mem_mb

    rows = []
    for p in sorted(Path(a.dir).glob("*/*.tsv")):
        t = pd.read_csv(p, sep="\t")
        bone, rule = p.parent.name, p.stem
        info_path = Path(a.results) / bone / "work" / "prepare.json"
        estimate = float("nan")
        if info_path.exists() and rule in _MODEL:
            estimate = estimate_mem_mb(rule, meshutil.read_json(info_path), a.field_spacing_mm, a.thin_spacing_mm,
                                       a.voxel_size_mm)
        rows.append({"bone": bone, "rule": rule, "s": float(t["s"].iloc[-1]),
                     "max_rss_mb": float(t["max_rss"].iloc[-1]) if "max_rss" in t else float("nan"),
                     "peak_rss_mb": logged_peak_mb(Path(a.logs) / bone / f"{rule}.log"),
                     "mem_mb_estimate": estimate})
    columns = ["bone", "rule", "s", "max_rss_mb", "peak_rss_mb", "mem_mb_estimate"]
    pd.DataFrame(rows, columns=columns).to_csv(a.out, index=False)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bonepipe", description=__doc__)
    sub = p.add_subparsers(dest="stage", required=True)

    def add(name, func, *specs):
        s = sub.add_parser(name)
        s.add_argument("--bone", default="bone", help="bone name (used in messages and seeds)")
        s.add_argument("--log", default=None, help="log file")
        for spec in specs:
            args, kw = spec
            s.add_argument(*args, **kw)
        s.set_defaults(func=func)

    def req(flag, **kw):
        return ([flag], {"required": True, **kw})

    def opt(flag, **kw):
        return ([flag], kw)

    add("torso", cmd_torso, req("--out"), opt("--scale", type=float, default=1.0))
    add("prepare", cmd_prepare, req("--mesh"), opt("--units", default="mm"), req("--outer"), req("--inner"),
        req("--anchor"), req("--info"), opt("--thickness-mm", type=float, default=0.25))
    add("field", cmd_field, req("--inner"), req("--out"), req("--waves"), req("--seed", type=int),
        opt("--n-waves", type=int, default=1000), opt("--wavelength-mm", type=float, default=0.75),
        opt("--spectral-width", type=float, default=0.0), opt("--cone-deg", type=float, default=None),
        opt("--samples-per-mm", type=float, default=5.0), opt("--buffer-mm", type=float, default=0.5),
        opt("--volume-fraction", type=float, default=0.5), opt("--full-box", action="store_true"),
        opt("--threads", type=int, default=1))
    add("iso", cmd_iso, req("--field"), req("--out"))
    add("clip", cmd_clip, req("--iso"), req("--anchor"), req("--out"), req("--info"))
    add("repair", cmd_repair, req("--mesh"), req("--out"), req("--info"))
    add("thin", cmd_thin, req("--mesh"), req("--anchor"), req("--waves"), req("--out"), req("--info"),
        opt("--target-mm", type=float, default=0.15), opt("--mode", default="proportional"),
        opt("--keep-fraction", type=float, default=None), opt("--rays", type=int, default=120),
        opt("--cone-deg", type=float, default=120.0), opt("--spacing-mm", type=float, default=0.1),
        opt("--threads", type=int, default=1))
    add("assemble", cmd_assemble, req("--outer"), req("--inner"), req("--thinned"), req("--cortical"),
        req("--trabecular"), req("--marrow"), req("--bone-out", dest="bone_mesh"), req("--info"))
    add("voxelize", cmd_voxelize, req("--outer"), req("--inner"), req("--trabecular"), req("--out"),
        req("--info"), opt("--voxel-size-mm", type=float, default=0.1))
    add("validate", cmd_validate, req("--inner"), req("--trabecular"), req("--marrow"), req("--voxel-info"),
        req("--labels"), req("--out"), opt("--bone-type", default=""), opt("--sdf-rays", type=int, default=30),
        opt("--n-subvolumes", type=int, default=2), opt("--subvolume-mm", type=float, default=2.0),
        opt("--subvolume-voxel-mm", type=float, default=0.02), opt("--sample-mm", type=float, default=4.0),
        opt("--seed", type=int, default=0))
    add("aggregate", cmd_aggregate, req("--out"), (["metrics"], {"nargs": "+"}))
    add("render", cmd_render, req("--cortical"), req("--trabecular"), req("--marrow"), req("--cutaway"),
        req("--thickness"), opt("--closeup-mm", type=float, default=3.0))
    add("figures", cmd_figures, req("--targets"), req("--benchmarks"), req("--histograms"), req("--torso"),
        req("--benchmark-plot"), req("--metrics", nargs="+"), req("--trabecular", nargs="+"))
    add("validation", cmd_validation, req("--morphometry"), req("--targets"), req("--csv"), req("--md"))
    add("benchmarks", cmd_benchmarks, req("--out"), req("--dir"), opt("--results", default="results"),
        opt("--field-spacing-mm", type=float, default=0.2), opt("--thin-spacing-mm", type=float, default=0.1),
        opt("--voxel-size-mm", type=float, default=0.1), opt("--logs", default="logs"))
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    meshutil.configure_logging(args.log, args.bone)
    t0 = time.time()
    try:
        args.func(args)
    except (ValueError, OSError) as exc:
        msg = str(exc)
        if not msg.startswith(args.bone):
            msg = f"{args.bone}: {msg}"
        log.debug("%s", traceback.format_exc())
        log.error("%s failed: %s", args.stage, msg)
        print(f"bonepipe {args.stage}: {msg}", file=sys.stderr)
        return 1
    log.info("%s done in %.1f s, peak memory %.0f MB", args.stage, time.time() - t0, peak_memory_mb())
    return 0


def peak_memory_mb() -> float:
    """This process's peak resident memory (MB): the kernel's high-water mark, not a sample.

    Snakemake's ``benchmark:`` samples memory every 0.5 s for the first 15 s
    of a job and every 30 s after, so it can miss the peak of a long job; the
    rules' logs carry this value and ``results/benchmarks.csv`` reads it back.
    """
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


PEAK_PATTERN = r"done in [0-9.]+ s, peak memory ([0-9]+) MB"


def logged_peak_mb(log_path) -> float:
    """The peak memory (MB) a rule's log reports at its end, NaN if none."""
    import re
    from pathlib import Path

    path = Path(log_path)
    if not path.is_file():
        return float("nan")
    found = re.findall(PEAK_PATTERN, path.read_text(errors="replace"))
    return float(found[-1]) if found else float("nan")


if __name__ == "__main__":
    sys.exit(main())
