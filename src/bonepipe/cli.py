"""Command-line entry points the Snakemake rules call (``bonepipe STAGE ...``).

Each subcommand parses its arguments, reads its inputs (:mod:`bonepipe.io`),
calls its stage's one entry point (:mod:`bonepipe.stages`) and writes the
outputs atomically. Every parameter a rule passes is required here: the
defaults live in ``config/schema.yaml`` alone. A problem with a bone's data
ends the command with a one-line error naming the bone (exit status 1),
never a half-written output.
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import sys
import time
import traceback
from pathlib import Path

from .heap import retain_freed_memory
from .io.files import atomic_write, link_or_copy, load_padded_field, read_json, save_npz, write_json
from .io.mesh import load_mesh, load_mesh_arrays, load_mesh_with_flags, save_mesh, save_mesh_with_flags
from .io.ply import ply_face_count
from .logs import configure_logging, peak_memory_mb, progress_reporter, stage_steps, start_heartbeat
from .resources.model import retained_heap_threshold_bytes

log = logging.getLogger("bonepipe")


def _options(a: argparse.Namespace, *names: str, **renamed: str) -> dict:
    """Parsed arguments as keyword arguments of a stage: ``names`` as they are, ``renamed`` as
    ``parameter="argument"``."""
    return {**{n: getattr(a, n) for n in names}, **{k: getattr(a, v) for k, v in renamed.items()}}


# thin and tune: how many threads they may use while cores of their machine stand idle
MOST_THREADS = ("--most-threads", {"type": int, "help": "threads while cores stand idle (= --threads: none borrowed)"})


def _cores(a: argparse.Namespace):
    """The threads a stage may use (:class:`bonepipe.cores.CoreBudget`): ``--threads``, and up to
    ``--most-threads`` while cores stand idle."""
    from .cores import CoreBudget

    a.cores = CoreBudget(a.threads, borrow=a.most_threads > a.threads, most=a.most_threads)  # main reports it
    return a.cores


def _axes_code(text: str) -> str:
    """An orientation code from the command line (``LAS``, ``LPS``, ...), checked, in capitals."""
    from .io.nifti import ras_matrix

    try:
        ras_matrix(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text.upper()


def scale_factors(text: str) -> list[float]:
    """A torso scale from the command line: ``0.35`` or ``x,y,z`` (``0.35,0.35,0.4``), checked.

    Returns
    -------
    list of float
        The three per-axis factors (:func:`bonepipe.phantom.torso_scale_factors`).
    """
    from .phantom import torso_scale_factors

    try:
        values = [float(t) for t in text.split(",")]
        return torso_scale_factors(values[0] if len(values) == 1 else values).tolist()
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def cmd_torso(a: argparse.Namespace) -> None:
    """The ``torso`` rule: build one bone of the built-in phantom and write its outer surface."""
    from .mesh.measure import mesh_volume
    from .phantom import build_bone

    mesh = build_bone(a.bone, scale=a.scale)
    save_mesh(mesh, a.out)
    log.info("built-in %s: %d triangles, %.0f mm3", a.bone, len(mesh.faces), mesh_volume(mesh))


def cmd_prepare(a: argparse.Namespace) -> None:
    """The ``prepare`` rule: outer, inner and anchor surfaces of a bone from its mesh, and their summary."""
    from .stages.prepare import prepare_bone

    outer, inner, anchor, info = prepare_bone(
        load_mesh(a.mesh, a.units), thickness_mm=a.thickness_mm, bone=a.bone, extent_range_mm=a.extent_range_mm
    )
    save_mesh(outer, a.outer)
    save_mesh(inner, a.inner)
    save_mesh(anchor, a.anchor)
    write_json(info, a.info)


def cmd_shape(a: argparse.Namespace) -> None:
    """The ``shape`` rule: the bone's size and shape measures for the memory model (``shape.json``)."""
    from .resources.shape import bone_shape

    write_json(bone_shape(load_mesh(a.outer), load_mesh(a.inner)), a.out)


def cmd_field(a: argparse.Namespace) -> None:
    """The ``field`` rule: the bone's field of Eq. (1) on its grid, and its waves and level."""
    from .frame import CentrelineFrame
    from .io.files import read_centreline
    from .resources.model import check_mem_budget
    from .stages.field import generate_field

    check_mem_budget(a.bone, a.largest_job_mb, a.mem_budget_mb)
    frame = None if a.centreline is None else CentrelineFrame(read_centreline(a.centreline))
    f = generate_field(
        load_mesh(a.inner),
        **_options(
            a,
            "bone",
            "n_waves",
            "wavelength_mm",
            "spectral_width",
            "samples_per_mm",
            "buffer_mm",
            "volume_fraction",
            global_seed="seed",
            cone_half_angle_deg="cone_deg",
            girdle_half_angle_deg="girdle_deg",
        ),
        restrict_to_bone=not a.full_box,
        frame=frame,
        threads=a.threads,
        progress=progress_reporter("field"),
    )
    save_npz(a.out, G=f["G"], origin_mm=f["origin_mm"], spacing_mm=f["spacing_mm"], level=f["level"])
    save_npz(
        a.waves,
        q=f["q"],
        theta=f["theta"],
        level=f["level"],
        seed=f["seed"],
        frame_origin_mm=f["frame_origin_mm"],
        volume_fraction=a.volume_fraction,
        **({} if frame is None else frame.to_arrays() | {"frame_jacobian_range": f["frame_jacobian_range"]}),
    )


def cmd_centreline(a: argparse.Namespace) -> None:
    """The ``centreline`` rule: a long curved bone's centreline (its field's frame), from its outer surface."""
    from .io.files import write_centreline
    from .stages.centreline import bone_centreline

    points, info = bone_centreline(load_mesh(a.outer), margin_mm=a.margin_mm, bone=a.bone)
    write_centreline(points, a.out)
    write_json(info, a.info)


def cmd_iso(a: argparse.Namespace) -> None:
    """The ``iso`` rule: the closed iso-surface of the field at its level (Eq. 2)."""
    from .stages.iso import extract_isosurface

    step = stage_steps("iso", {"read": 0.2, "contour": 0.75, "write": 0.05})  # full-size T6: 4 s
    step("read")
    G, origin, spacing, level = load_padded_field(a.field)
    step("contour")
    mesh = extract_isosurface(G, origin, spacing, level, pad=False)
    del G
    step("write")
    save_mesh(mesh, a.out)


def _keep_freed_memory(stage: str, mesh_path: str) -> None:
    """Keep freed memory in this process's heap where the stage's estimate counts on it (a Boolean,
    a mesh's pieces cut and copied: the same large vectors reused, not faulted in again)."""
    threshold_bytes = retained_heap_threshold_bytes(stage, ply_face_count(mesh_path))
    if threshold_bytes is not None:
        retain_freed_memory(threshold_bytes, threshold_bytes)


def cmd_clip(a: argparse.Namespace) -> None:
    """The ``clip`` rule: the iso-surface solid intersected with the anchor surface, with vertex flags."""
    from .stages.clip import clip_to_bone

    step = stage_steps("clip", {"read": 0.04, "Booleans": 0.92, "write": 0.04})  # full-size T6: 14 s
    step("read")
    _keep_freed_memory("clip", a.iso)
    iso, anchor = load_mesh(a.iso), load_mesh(a.anchor)
    step("Booleans")
    mesh, flags, info = clip_to_bone(iso, anchor, band_min_faces=a.band_min_faces, bone=a.bone, progress=step.within)
    del iso
    step("write")
    save_mesh_with_flags(mesh, flags, a.out)
    write_json(info, a.info)


def cmd_repair(a: argparse.Namespace) -> None:
    """The ``repair`` rule: the clipped surface made a closed 2-manifold without self-intersections."""
    from .stages.repair import repair_surface

    step = stage_steps("repair", {"read": 0.02, "repair": 0.96, "write": 0.02})  # full-size T6: 26 s
    step("read")
    clipped, flags = load_mesh_with_flags(a.mesh)
    step("repair")
    mesh, flags, report = repair_surface(clipped, flags, bone=a.bone)
    del clipped
    step("write")
    save_mesh_with_flags(mesh, flags, a.out)
    write_json(report, a.info)


def cmd_thin(a: argparse.Namespace) -> None:
    """The ``thin`` rule: the trabecular surface thinned by the SDF rule."""
    import numpy as np

    from .frame import CentrelineFrame
    from .stages.thin import thin_trabecular

    # shares of a full-size T6's thin (222 s): the shape diameter and the extraction about equal
    step = stage_steps("thin", {"read": 0.01, "shape diameter": 0.46, "extraction": 0.52, "write": 0.01})
    step("read")
    mesh, flags = load_mesh_with_flags(a.mesh)
    with np.load(a.waves) as w:
        q, theta, level = w["q"], w["theta"], float(w["level"])
        frame = CentrelineFrame.from_waves(w)
    out, info = thin_trabecular(
        mesh,
        flags,
        load_mesh(a.anchor),
        q,
        theta,
        level,
        target_mm=a.target_mm,
        mode=a.mode,
        keep_fraction=a.keep_fraction,
        rays=a.rays,
        cone_deg=a.cone_deg,
        sdf_sample_mm=a.sdf_sample_mm,
        spacing_mm=a.spacing_mm,
        max_passes=a.max_passes,
        tolerance=a.tolerance,
        bone=a.bone,
        progress=step.within,
        step=step,
        threads=_cores(a),
        frame=frame,
        bv_tv_target_pct=a.bv_tv_target_pct,
        inner=load_mesh(a.inner) if a.bv_tv_target_pct is not None else None,
    )
    step("write")
    save_mesh(out, a.out)
    write_json(info, a.info)


def cmd_tune(a: argparse.Namespace) -> None:
    """The ``tune`` rule: the thinned surface with its thinnest necks cut to the Conn.D target."""
    from .stages.tune import tune_connectivity

    if a.conn_d_target_mm3 is None:
        # nothing to tune: the output is the thinned surface itself (a link, not a copy of a large
        # mesh); validate measures its connectivity
        link_or_copy(a.mesh, a.out)
        write_json({"conn_d_target_mm3": None, "rounds": [], "stopped": "no target"}, a.info)
        return

    out, info = tune_connectivity(
        load_mesh(a.mesh),
        load_mesh(a.anchor),
        conn_d_target_mm3=a.conn_d_target_mm3,
        tolerance=a.tolerance,
        max_rounds=a.max_rounds,
        cut_radius_ratio=a.cut_radius_ratio,
        rays=a.rays,
        cone_deg=a.cone_deg,
        sdf_sample_mm=a.sdf_sample_mm,
        margin_mm=a.margin_mm,
        bone=a.bone,
        progress=progress_reporter("tune", every_s=0.0, unit="rounds at most"),
        threads=_cores(a),
    )
    save_mesh(out, a.out)
    write_json(info, a.info)


def cmd_assemble(a: argparse.Namespace) -> None:
    """The ``assemble`` rule: cortical, trabecular, bone and marrow surfaces (Eq. 3), each written when final."""
    from .stages.assemble import ASSEMBLE_STEPS, assemble_bone

    paths = {"cortical": a.cortical, "trabecular": a.trabecular, "marrow": a.marrow, "bone": a.bone_mesh}
    # each mesh is written as soon as it is final (not all held at once); the info file last, so
    # a crash leaves the job incomplete for snakemake
    step = stage_steps("assemble", ASSEMBLE_STEPS)
    step("read")
    _keep_freed_memory("assemble", a.thinned)
    _, info = assemble_bone(
        load_mesh(a.outer),
        load_mesh(a.inner),
        load_mesh(a.thinned),
        band_min_faces=a.band_min_faces,
        bone=a.bone,
        sink=lambda name, mesh: save_mesh(mesh, paths[name]),
        release_anchored=True,
        step=step,
    )
    write_json(info, a.info)


def cmd_voxelize(a: argparse.Namespace) -> None:
    """The ``voxelize`` rule: the bone's label volume as NIfTI, and its summary."""
    from .io.nifti import save_labels_nifti
    from .stages.voxelize import voxelize_bone

    labels, origin, info = voxelize_bone(
        load_mesh(a.outer),
        load_mesh(a.inner),
        load_mesh_arrays(a.trabecular),
        voxel_size_mm=a.voxel_size_mm,
        progress=progress_reporter("voxelize"),
    )
    save_labels_nifti(labels, origin, a.voxel_size_mm, a.out, axes=a.axes)
    write_json(info, a.info)


def cmd_validate(a: argparse.Namespace) -> None:
    """The ``validate`` rule: every metric of one bone (``metrics.json``)."""
    import numpy as np

    from .frame import CentrelineFrame
    from .io.nifti import load_labels_nifti
    from .stages.validate import VALIDATE_STEPS, measure_bone

    with np.load(a.waves) as w:
        frame = CentrelineFrame.from_waves(w)
    # read where sliced: the sample cubes are a few million of a long bone's billions of voxels
    labels, voxel_mm = load_labels_nifti(a.labels, in_memory=False)
    # the two large surfaces are loaded in turn (one held at a time)
    metrics = measure_bone(
        load_mesh(a.inner),
        lambda: load_mesh(a.trabecular),
        lambda: load_mesh(a.marrow),
        labels,
        voxel_mm,
        read_json(a.voxel_info),
        **_options(
            a,
            "bone",
            "bone_type",
            "sdf_rays",
            "sdf_sample_mm",
            "n_subvolumes",
            "subvolume_mm",
            "subvolume_voxel_mm",
            "sample_mm",
            "margin_mm",
            "seed",
            "check_voxel_mm",
            "check_cube_mm",
            "n_connectivity_cubes",
            "n_fabric_cubes",
            "fabric_cube_mm",
            "fabric_voxel_mm",
            "fabric_axis",
        ),
        known_stats=read_json(a.assemble_info),
        frame=frame,
        step=stage_steps("validate", VALIDATE_STEPS),
    )
    write_json(metrics, a.out)


def cmd_aggregate(a: argparse.Namespace) -> None:
    """The ``aggregate`` rule: the bones' metrics as one table (``morphometry.csv``)."""
    from .stages.aggregate import morphometry_table

    table = morphometry_table([read_json(p) for p in a.metrics])
    with atomic_write(a.out) as tmp:
        table.to_csv(tmp, index=False)


def cmd_validation(a: argparse.Namespace) -> None:
    """The ``validation`` rule: the model's means against the empirical ranges, as CSV and Markdown."""
    import pandas as pd

    from .morphometry.targets import load_targets
    from .stages.validation import validate_against_targets

    table, markdown = validate_against_targets(pd.read_csv(a.morphometry), load_targets(a.targets))
    with atomic_write(a.csv) as tmp:
        table.to_csv(tmp, index=False)
    with atomic_write(a.md) as tmp:
        tmp.write_text(markdown + "\n")


def cmd_density_scan(a: argparse.Namespace) -> None:
    """The ``density_scan`` rule: the scan's bones side by side, as CSV and a figure."""
    from .plotting import plot_density_scan
    from .stages.density_scan import density_scan_table

    metrics = [read_json(p) for p in a.metrics]
    targets = [None if t in ("", "none") else float(t) for t in a.targets_pct.split(",")]
    table = density_scan_table(metrics, targets, a.voxel_mm)
    with atomic_write(a.csv) as tmp:
        table.to_csv(tmp, index=False)
    images = dict(zip([m["bone"] for m in metrics], a.images))
    with atomic_write(a.figure) as tmp:
        plot_density_scan(table, images, tmp)


def cmd_calibrate(a: argparse.Namespace) -> None:
    """The ``calibrate`` rule: per bone type, the structure nearest the centre of its ranges, as YAML."""
    import json
    from functools import partial

    import pandas as pd
    import yaml

    from .morphometry.targets import load_targets
    from .pipeline import cube_bone_metrics
    from .stages.calibrate import LENGTH_POWER, MIN_LARGEST_PIECE, calibrate_bone_types

    s = json.loads(a.settings)
    targets = load_targets(a.targets)
    ranges = {t: {k: tuple(v["range"]) for k, v in targets[t].items() if k in LENGTH_POWER} for t in s["bone_types"]}
    c = s["calibrate"]
    build = partial(
        cube_bone_metrics,
        bone_mm=c["bone_mm"],
        measure_mm=c["measure_mm"],
        voxel_mm=c["voxel_mm"],
        margin_mm=s["margin_mm"],
        cortical_thickness_mm=s["cortical_thickness_mm"],
        clip_band_min_faces=s["clip"]["band_min_faces"],
        field=s["field"],
        thin=s["thin"],
        seed=s["seed"],
        min_largest_piece=MIN_LARGEST_PIECE,
    )
    per_type, grid = calibrate_bone_types(
        ranges,
        axes=c,
        thickness_target_mm=s["thickness_target_mm"],
        reference_wavelength_mm=c["reference_wavelength_mm"],
        refinements=c["refinements"],
        refined_candidates=c["refined_candidates"],
        samples_per_mm=s["field"]["samples_per_mm"],
        build=build,
        progress=progress_reporter("calibrate"),
    )
    for bone_type, path in zip(s["bone_types"], a.out):
        record = {
            "bone_type": bone_type,
            "seed": s["seed"],
            "ranges": {k: list(v) for k, v in ranges[bone_type].items()},
        }
        with atomic_write(path) as tmp:
            tmp.write_text(yaml.safe_dump(record | per_type[bone_type], sort_keys=False))
    rows = [{k: v for k, v in g.items() if k != "metrics"} | g["metrics"] for g in grid]
    with atomic_write(a.grid) as tmp:
        pd.DataFrame(rows).to_csv(tmp, index=False)


def cmd_render(a: argparse.Namespace) -> None:
    """The ``render`` rule: the bone's cut-away and thickness close-up figures."""
    from .stages.render import render_bone

    _keep_freed_memory("render", a.trabecular)
    with (
        atomic_write(a.cutaway) as cutaway,
        atomic_write(a.thickness) as thickness,
        atomic_write(a.preview) as preview,
    ):
        render_bone(
            load_mesh(a.cortical),
            lambda: load_mesh_arrays(a.trabecular),
            lambda: load_mesh_arrays(a.marrow),
            cutaway_path=cutaway,
            thickness_path=thickness,
            preview_path=preview,
            closeup_mm=a.closeup_mm,
            preview_faces=a.preview_faces,
            axes=a.axes,
            step=stage_steps("render", {"thickness close-up": 0.3, "cut-away": 0.7}),  # full-size T6: 28 s
        )


def cmd_figures(a: argparse.Namespace) -> None:
    """The ``figures`` rule: the torso, histogram and benchmark figures."""
    import pandas as pd

    from .morphometry.targets import load_targets
    from .stages.figures import make_figures

    if len(a.axes) != len(a.previews):
        raise ValueError(f"figures: {len(a.axes)} --axes codes for {len(a.previews)} --previews surfaces")
    with (
        atomic_write(a.histograms) as histograms,
        atomic_write(a.torso) as torso,
        atomic_write(a.benchmark_plot) as benchmark_plot,
    ):
        make_figures(
            [read_json(p) for p in a.metrics],
            load_targets(a.targets),
            {Path(p).parent.name: p for p in a.previews},
            pd.read_csv(a.benchmarks),
            axes=dict(zip((Path(p).parent.name for p in a.previews), a.axes)),
            histograms_path=histograms,
            torso_path=torso,
            benchmark_plot_path=benchmark_plot,
        )


def cmd_benchmarks(a: argparse.Namespace) -> None:
    """The ``benchmarks`` rule: every job's time and memory beside its estimate (``benchmarks.csv``)."""
    from .stages.benchmarks import benchmark_table

    table = benchmark_table(
        a.dir,
        a.results,
        a.logs,
        field_spacing_mm=a.field_spacing_mm,
        thin_spacing_mm=a.thin_spacing_mm,
        voxel_size_mm=a.voxel_size_mm,
        band_min_faces={"clip": a.clip_band_min_faces, "assemble": a.assemble_band_min_faces},
    )
    with atomic_write(a.out) as tmp:
        table.to_csv(tmp, index=False)


def cmd_ctphantom(a: argparse.Namespace) -> None:
    """The ``ctphantom`` rule: the bone in a body section as an XCIST voxelized phantom, and its summary."""
    from .stages.ctphantom import export_ct_phantom

    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    info = export_ct_phantom(
        load_mesh(a.outer),
        load_mesh(a.inner),
        load_mesh_arrays(a.trabecular),
        out_json=a.out,
        progress=progress_reporter("ctphantom"),
        **_options(a, "slab_mm", "voxel_size_mm", "supersample", "body_diameter_mm", "body_voxel_mm"),
    )
    write_json(info, a.info)


def cmd_ctsim(a: argparse.Namespace) -> None:
    """The ``ctsim`` rule: one system's scan of a phantom, each reconstruction as NIfTI in HU."""
    import json
    import shutil
    import tempfile

    from .io.nifti import save_image_nifti
    from .stages.ctsim import simulate_ct

    ct = json.loads(a.ct_config)
    system = ct["systems"][a.system]
    protocol = {**ct["protocol"], "scan_fov_mm": ct["scan_fov_factor"] * ct["body_diameter_mm"]}
    info = read_json(a.phantom_info)
    work = Path(tempfile.mkdtemp(prefix=f"ctsim-{a.bone}-{a.system}-"))
    try:
        out = simulate_ct(
            a.phantom,
            info,
            system=system,
            protocol=protocol,
            recons=ct["recons"],
            workdir=work,
            seed=a.seed,
            threads=a.threads,
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    summary = {"system": a.system, **system, "protocol": protocol, "scan_s": out["scan_s"], "images": {}}
    for name in ct["recons"]:
        r = out[name]
        path = Path(a.out_dir) / f"{a.system}_{name}.nii.gz"
        save_image_nifti(
            r["image"],
            r["origin_mm"],
            r["spacing_mm"],
            path,
            axes=a.axes,
            description=f"bonepipe CT {a.system} {name} HU",
        )
        summary["images"][name] = {
            "path": str(path),
            "shape": list(r["image"].shape),
            "spacing_mm": r["spacing_mm"].tolist(),
            **({"mtf": r["mtf"]} if "mtf" in r else {}),
        }
    write_json(summary, a.info)


def cmd_ctmorph(a: argparse.Namespace) -> None:
    """The ``ctmorph`` rule: each CT image's morphometry against the truth in the same region."""
    import pandas as pd

    from .ct.xcist import midpoint_threshold_hu
    from .io.nifti import load_image_nifti
    from .stages.ctmorph import ct_morphometry

    images = {}
    for path in a.images:
        system, recon = Path(path).name.removesuffix(".nii.gz").rsplit("_", 1)
        images[(system, recon)] = load_image_nifti(path, axes=a.axes)
    rule = {"midpoint": lambda: midpoint_threshold_hu(a.effective_kev), "otsu": lambda: "otsu"}
    threshold = rule[a.threshold_hu]() if a.threshold_hu in rule else float(a.threshold_hu)
    rows, region, panels = ct_morphometry(
        load_mesh(a.inner),
        load_mesh_arrays(a.trabecular),
        images,
        threshold_hu=threshold,
        **_options(a, "analysis_voxel_mm", "roi_mm", "roi_margin_mm"),
    )
    table = pd.DataFrame(rows)
    table.insert(0, "bone", a.bone)
    with atomic_write(a.out) as tmp:
        table.to_csv(tmp, index=False)
    save_npz(a.panels, **panels)
    write_json({**region, "threshold_hu": threshold}, a.info)


def cmd_ctreport(a: argparse.Namespace) -> None:
    """The ``ctreport`` rule: the pilot's table (``image_vs_truth.csv``) and figures."""
    import numpy as np
    import pandas as pd

    from .stages.ctreport import ct_report

    scans = []
    for path in a.scans:
        scan = read_json(path)
        scan["bone"] = Path(path).parent.name
        scans.append(scan)
    panels = {}
    for path in a.panels:
        with np.load(path) as npz:
            panels[Path(path).parent.name] = {k: npz[k] for k in npz.files}
    ct_report(
        [pd.read_csv(p) for p in a.morphometry],
        scans,
        panels,
        table_path=a.out,
        panel_png=a.panel_png,
        mtf_png=a.mtf_png,
    )


def build_parser() -> argparse.ArgumentParser:
    """The ``bonepipe`` argument parser: one subcommand per rule, every parameter required.

    Every subcommand also takes ``--bone`` (default ``bone``) and ``--log``;
    the only other optional flags are ``field --cone-deg``/``--girdle-deg``/
    ``--centreline``/``--full-box`` and ``thin --keep-fraction``/``--bv-tv-target-pct``. Each subcommand's handler is its ``func`` default.

    Returns
    -------
    argparse.ArgumentParser
        The parser (``prog="bonepipe"``, the module docstring as description).
    """
    p = argparse.ArgumentParser(prog="bonepipe", description=__doc__)
    sub = p.add_subparsers(dest="stage", required=True)

    def add(name, func, *flags):
        s = sub.add_parser(name)
        s.add_argument("--bone", default="bone", help="bone name (used in messages and seeds)")
        s.add_argument("--log", default=None, help="log file")
        for flag in flags:
            if isinstance(flag, tuple):
                s.add_argument(flag[0], required=True, **flag[1])
            else:
                s.add_argument(flag, required=True)
        s.set_defaults(func=func)

    def num(flag, kind=float, **kw):
        return (flag, {"type": kind, **kw})

    add("torso", cmd_torso, "--out", ("--scale", {"type": scale_factors, "help": "one factor, or x,y,z"}))
    add(
        "prepare",
        cmd_prepare,
        "--mesh",
        ("--units", {"choices": ["mm", "cm", "m"]}),
        "--outer",
        "--inner",
        "--anchor",
        "--info",
        num("--thickness-mm"),
        num("--extent-range-mm", nargs=2),
    )
    add("shape", cmd_shape, "--outer", "--inner", "--out")
    f = sub.choices
    add(
        "field",
        cmd_field,
        "--inner",
        "--out",
        "--waves",
        num("--seed", int),
        num("--n-waves", int),
        num("--wavelength-mm"),
        num("--spectral-width"),
        num("--samples-per-mm"),
        num("--buffer-mm"),
        num("--volume-fraction"),
        num("--threads", int),
        num("--largest-job-mb", int, help="the bone's largest job estimate (MB), checked first"),
        num("--mem-budget-mb", int, help="the most one job may ask for (MB); 0: no budget"),
    )
    f["field"].add_argument("--cone-deg", type=float, default=None, help="plate-like cone (deg); omit: isotropic")
    f["field"].add_argument(
        "--girdle-deg", type=float, default=None, help="girdle across the principal axis (deg); omit: none"
    )
    f["field"].add_argument(
        "--centreline", default=None, help="centreline CSV (x, y, z mm): draw the field in its frame; omit: world"
    )
    f["field"].add_argument("--full-box", action="store_true", help="evaluate the whole bounding box")

    add("centreline", cmd_centreline, "--outer", "--out", "--info", num("--margin-mm"))
    add(
        "density-scan",
        cmd_density_scan,
        ("--metrics", {"nargs": "+"}),
        ("--images", {"nargs": "+"}),
        "--targets-pct",
        num("--voxel-mm"),
        "--csv",
        "--figure",
    )
    add("iso", cmd_iso, "--field", "--out")
    add("clip", cmd_clip, "--iso", "--anchor", "--out", "--info", num("--band-min-faces", int))
    add("repair", cmd_repair, "--mesh", "--out", "--info")
    add(
        "thin",
        cmd_thin,
        "--mesh",
        "--anchor",
        "--inner",
        "--waves",
        "--out",
        "--info",
        num("--target-mm"),
        ("--mode", {"choices": ["proportional", "above_target"]}),
        num("--rays", int),
        num("--cone-deg"),
        num("--sdf-sample-mm"),
        num("--spacing-mm"),
        num("--max-passes", int),
        num("--tolerance"),
        num("--threads", int),
        MOST_THREADS,
    )
    f["thin"].add_argument("--keep-fraction", type=float, default=None, help="s of the proportional rule")
    f["thin"].add_argument(
        "--bv-tv-target-pct", type=float, default=None, help="BV/TV (%%) the first pass's move is scaled to; omit: none"
    )
    add(
        "tune",
        cmd_tune,
        "--mesh",
        "--anchor",
        "--out",
        "--info",
        num("--tolerance"),
        num("--max-rounds", int),
        num("--cut-radius-ratio"),
        num("--rays", int),
        num("--cone-deg"),
        num("--sdf-sample-mm"),
        num("--margin-mm"),
        num("--threads", int),
        MOST_THREADS,
    )
    f["tune"].add_argument("--conn-d-target-mm3", type=float, default=None, help="Conn.D target (none: no tuning)")
    add(
        "assemble",
        cmd_assemble,
        "--outer",
        "--inner",
        "--thinned",
        "--cortical",
        "--trabecular",
        "--marrow",
        ("--bone-out", {"dest": "bone_mesh"}),
        "--info",
        num("--band-min-faces", int),
    )
    add(
        "voxelize",
        cmd_voxelize,
        "--outer",
        "--inner",
        "--trabecular",
        "--out",
        "--info",
        num("--voxel-size-mm"),
        ("--axes", {"type": _axes_code}),
    )
    add(
        "validate",
        cmd_validate,
        "--inner",
        "--trabecular",
        "--marrow",
        "--voxel-info",
        "--assemble-info",
        "--labels",
        "--waves",
        "--out",
        "--bone-type",
        num("--sdf-rays", int),
        num("--sdf-sample-mm"),
        num("--n-subvolumes", int),
        num("--subvolume-mm"),
        num("--subvolume-voxel-mm"),
        num("--sample-mm"),
        num("--margin-mm"),
        num("--seed", int),
        num("--check-voxel-mm"),
        num("--check-cube-mm"),
        num("--n-connectivity-cubes", int),
        num("--n-fabric-cubes", int),
        num("--fabric-cube-mm"),
        num("--fabric-voxel-mm"),
        ("--fabric-axis", {"choices": ["longest", "shortest"], "help": "MIL axis compared with the principal one"}),
    )
    add("calibrate", cmd_calibrate, ("--targets", {"nargs": "+"}), "--settings", "--grid")
    f["calibrate"].add_argument("--out", nargs="+", required=True, help="one YAML per bone type, in --settings' order")
    add("aggregate", cmd_aggregate, "--out")
    f["aggregate"].add_argument("metrics", nargs="+")
    add(
        "render",
        cmd_render,
        "--cortical",
        "--trabecular",
        "--marrow",
        "--cutaway",
        "--thickness",
        "--preview",
        num("--closeup-mm"),
        num("--preview-faces", int),
        ("--axes", {"type": _axes_code}),
    )
    add(
        "figures",
        cmd_figures,
        ("--targets", {"nargs": "+"}),
        "--benchmarks",
        "--histograms",
        "--torso",
        "--benchmark-plot",
        ("--metrics", {"nargs": "+"}),
        ("--previews", {"nargs": "+"}),
        ("--axes", {"nargs": "+", "type": _axes_code}),
    )
    add("validation", cmd_validation, "--morphometry", ("--targets", {"nargs": "+"}), "--csv", "--md")
    add(
        "benchmarks",
        cmd_benchmarks,
        "--out",
        "--dir",
        "--results",
        "--logs",
        num("--field-spacing-mm"),
        num("--thin-spacing-mm"),
        num("--voxel-size-mm"),
        num("--clip-band-min-faces", int),
        num("--assemble-band-min-faces", int),
    )
    add(
        "ctphantom",
        cmd_ctphantom,
        "--outer",
        "--inner",
        "--trabecular",
        "--out",
        "--info",
        num("--slab-mm"),
        num("--voxel-size-mm"),
        num("--supersample", int),
        num("--body-diameter-mm"),
        num("--body-voxel-mm"),
    )
    add(
        "ctsim",
        cmd_ctsim,
        "--phantom",
        "--phantom-info",
        "--system",
        "--ct-config",
        "--out-dir",
        "--info",
        num("--seed", int),
        num("--threads", int),
        ("--axes", {"type": _axes_code}),
    )
    add(
        "ctmorph",
        cmd_ctmorph,
        "--inner",
        "--trabecular",
        ("--images", {"nargs": "+"}),
        "--out",
        "--panels",
        "--info",
        "--threshold-hu",
        num("--effective-kev"),
        num("--analysis-voxel-mm"),
        num("--roi-mm"),
        num("--roi-margin-mm"),
        ("--axes", {"type": _axes_code}),
    )
    add(
        "ctreport",
        cmd_ctreport,
        ("--morphometry", {"nargs": "+"}),
        ("--scans", {"nargs": "+"}),
        ("--panels", {"nargs": "+"}),
        "--out",
        "--panel-png",
        "--mtf-png",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one stage; return the exit status (1 with a one-line message naming the bone on bad data).

    A ``ValueError`` (including :class:`bonepipe.errors.BoneError`) or
    ``OSError`` is logged and printed to stderr as ``bonepipe STAGE: bone:
    message`` instead of a traceback; on success the log's last line gives the
    time and peak memory (:func:`bonepipe.logs.peak_memory_mb`).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 1 on a data or file error.
    """
    args = build_parser().parse_args(argv)
    # the stages parallelize explicitly (--threads): OpenMP libraries (pykdtree's queries) get one
    # thread unless told otherwise, so that two jobs on two cores do not oversubscribe them
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    configure_logging(args.log, args.bone)
    # what the imports made is never garbage: set aside, the cycle collections that free dropped
    # meshes (bonepipe.mesh.memory) scan only what the stage makes (voxelize ran 40 of 0.1 s);
    # given back to the collector at the end, for a caller that runs stages in its own process
    gc.freeze()
    t0 = time.time()
    heartbeat = start_heartbeat(args.stage)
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
    finally:
        heartbeat.set()
        gc.unfreeze()
    cores = getattr(args, "cores", None)
    if cores is not None and cores.borrow:
        log.info(
            "%s: %.2f threads allowed on average (%d granted, more while cores stood idle)",
            args.stage,
            cores.mean_threads(),
            cores.granted,
        )
    log.info("%s done in %.1f s, peak memory %.0f MB", args.stage, time.time() - t0, peak_memory_mb())
    return 0


if __name__ == "__main__":
    sys.exit(main())
