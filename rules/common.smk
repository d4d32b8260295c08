# Bone sheet, paths and resource functions (wiring only; logic lives in src/bonepipe).
import json
import os
from types import SimpleNamespace

import pandas as pd
from snakemake.exceptions import WorkflowError

from bonepipe.config import (
    bone_type_settings,
    bone_types,
    builtin_bone,
    check_bone_sheet,
    check_torso_scale,
    fabric_axis,
    thin_settings,
)
from bonepipe.io.ply import ply_face_count  # NumPy only: cheap to import here
from bonepipe.phantom.names import BONE_NAMES
from bonepipe.resources.model import JOB_OVERHEAD_MB, estimate_mem_mb, figures_mem_mb
from bonepipe.resources.runtime import estimate_runtime_min

BONEPIPE = f"PYTHONPATH={SRC}${{PYTHONPATH:+:$PYTHONPATH}} python -m bonepipe.cli"


def workflow_path(path):
    """A path from the config, absolute: the working directory first, then the workflow's (so a
    cohort's prefix, which only relative paths take, never moves a user's file)."""
    if os.path.isabs(path) or os.path.exists(path):
        return os.path.abspath(path)
    return os.path.join(workflow.basedir, path)


def tree_path(path):
    """Where a path of this phantom's tree is on disk (a cohort's phantom: under cohort/NAME), for
    the functions that read files while the DAG is built."""
    return os.path.join(config["tree"], path)


def load_bone_sheet():
    path = workflow_path(config["bone_sheet"])
    sheet = pd.read_csv(path, sep="\t", dtype=str, comment="#").fillna("")
    check_bone_sheet(sheet.to_dict("records"), path)  # config/bone_sheet.schema.yaml
    if config["include"]:
        unknown = sorted(set(config["include"]) - set(sheet["name"]))
        if unknown:
            raise ValueError(f"config include: bones not in the sheet: {unknown}")
        sheet = sheet[sheet["name"].isin(config["include"])]
    check_torso_scale(config["torso_scale"], list(sheet["path"]), path)
    unknown = [
        f"{n} ({p})"
        for n, p in zip(sheet["name"], sheet["path"])
        if p.startswith("builtin:") and builtin_bone(n, p) not in BONE_NAMES
    ]
    if unknown:
        raise ValueError(
            f"bone sheet {path}: not built-in bones: {', '.join(unknown)} (use one of {', '.join(BONE_NAMES)})"
        )
    return sheet.set_index("name", drop=False)


BONES = load_bone_sheet()


wildcard_constraints:
    bone="|".join(BONES.index),


def target_files():
    """The empirical ranges: config targets, then its overrides (a preset's ranges) in order."""
    return [workflow_path(p) for p in [config["targets"], *config["targets_overrides"]]]


def builtin_name(row):
    """The built-in bone a sheet row takes (path `builtin`: its own name; `builtin:T9`: T9), or None."""
    return builtin_bone(row["name"], row["path"])


def torso_scale_text():
    """The config's torso_scale for the command line: one factor, or x,y,z."""
    scale = config["torso_scale"]
    return ",".join(str(s) for s in scale) if isinstance(scale, list) else str(scale)


def bone_source(wildcards):
    row = BONES.loc[wildcards.bone]
    name = builtin_name(row)
    return f"resources/bones/{name}.stl" if name else workflow_path(row["path"])


def bone_units(wildcards):
    row = BONES.loc[wildcards.bone]
    return "mm" if builtin_name(row) else row["units"]


def bone_axes(bone):
    """The orientation code of a bone's frame: its sheet's `axes` column, else LAS (the built-in torso's)."""
    row = BONES.loc[bone]
    return row["axes"].upper() if "axes" in row.index and row["axes"] != "" else "LAS"


def bone_param(key):
    """A per-type setting of the bone (bone_types, with the defaults under bone_types.default)."""
    return lambda wildcards: bone_type_settings(config, BONES.loc[wildcards.bone, "type"])[key]


def bone_fabric_axis(wildcards):
    """The fabric axis validate compares with the bone's principal one (bonepipe.config.fabric_axis)."""
    return fabric_axis(bone_type_settings(config, BONES.loc[wildcards.bone, "type"]))


def centreline_input(wildcards):
    """The bone's centreline where its type draws the field in the centreline frame (else none)."""
    if bone_type_settings(config, BONES.loc[wildcards.bone, "type"])["frame"] == "centreline":
        return {"centreline": f"results/{wildcards.bone}/centreline.csv"}
    return {}


def centreline_flag(wildcards, input):
    return f"--centreline {input.centreline}" if "centreline" in input.keys() else ""


def bone_settings(wildcards):
    """A bone's settings: its type's, with the bone's own columns in the bone sheet over them."""
    row = BONES.loc[wildcards.bone]
    settings = bone_type_settings(config, row["type"])
    return settings | {k: float(row[k]) for k in settings if k in row.index and row[k] != ""}


def bone_setting(wildcards, key):
    """One of a bone's settings (:func:`bone_settings`); None where neither sets it."""
    return bone_settings(wildcards).get(key)


def thin_options(wildcards):
    """thin's settings for a bone as its CLI options (bonepipe.config.thin_settings); unset ones left out."""
    settings = thin_settings(config["thin"], bone_settings(wildcards))
    return " ".join(f"--{k.replace('_', '-')} {v}" for k, v in settings.items() if v is not None)


def bv_tv_target_text(bone):
    """A bone's BV/TV target as text for a command line ("none" without one)."""
    v = bone_setting(SimpleNamespace(bone=bone), "bv_tv_target_pct")
    return "none" if v is None else f"{v:g}"


def check_voxel_mm(wildcards):
    """The resolution check's voxel size for a bone: the first bone of each type in the sheet, or every bone."""
    check = config["validate"]["check_voxel_mm"]
    if config["validate"]["check_bones"] == "all":
        return check
    bone_type = BONES.loc[wildcards.bone, "type"]
    return check if BONES.index[BONES["type"] == bone_type][0] == wildcards.bone else 0


def optional_flag(flag, key):
    """``flag value`` of a bone's setting (:func:`bone_setting`), nothing where it is unset."""

    def value(wildcards):
        v = bone_setting(wildcards, key)
        return "" if v is None else f"{flag} {v}"

    return value


# each stage's mesh input, whose face count (once it exists) picks the Boolean path of clip and
# assemble (whole or band) and sets the estimate of the stages that hold it (resources.model)
# (bonepipe.resources.inputs.INPUT_FACES finds the same counts in the stages' summaries)
MESH_INPUT = {
    "clip": "results/{bone}/work/iso.ply",
    "thin": "results/{bone}/work/repaired.ply",
    "tune": "results/{bone}/work/thinned.ply",
    "assemble": "results/{bone}/work/tuned.ply",
    "render": "results/{bone}/trabecular.ply",
    "voxelize": "results/{bone}/trabecular.ply",
    "validate": "results/{bone}/trabecular.ply",
}


def bone_shape_json(bone):
    """The bone's shape.json (the shape rule's measures), or None before it exists."""
    path = tree_path(f"results/{bone}/work/shape.json")
    if not os.path.exists(path):
        return None
    with open(path) as fh:
        return json.load(fh)


def bone_priority(wildcards):
    """A bone's jobs go before a smaller bone's: its TV (cm^3) once shape.json exists, else 0.
    The largest bone's chain of stages is a run's longest, so starting it first shortens the run's tail."""
    shape = bone_shape_json(wildcards.bone)
    return 0 if shape is None else round(shape["tv_mm3"] / 1000.0, 3)


def most_threads(wildcards, threads):
    """Threads thin and tune may use while cores stand idle (config borrow_idle_cores): the run's
    --cores, so that a run given one core keeps to it; their own threads when not borrowing, and
    on a cluster executor, which has no total of cores (its jobs keep to their own)."""
    if not config["borrow_idle_cores"]:
        return threads
    try:
        cores = workflow.cores
    except WorkflowError:
        return threads
    return max(threads, cores or 1)


def mem_mb(stage):
    """mem_mb from the bone's shape.json and its type's field (for the stages with a mesh input also
    that mesh's face count, once it exists), grown on each retry."""

    def estimate(wildcards, attempt):
        shape = bone_shape_json(wildcards.bone)
        if stage in ("prepare", "shape") or shape is None:
            return (2000 + JOB_OVERHEAD_MB) * attempt
        surface = tree_path(MESH_INPUT[stage].format(bone=wildcards.bone)) if stage in MESH_INPUT else ""
        faces = ply_face_count(surface) if surface and os.path.exists(surface) else None
        return JOB_OVERHEAD_MB * attempt + estimate_mem_mb(
            stage,
            shape,
            field_spacing_mm=1.0 / config["field"]["samples_per_mm"],
            thin_spacing_mm=config["thin"]["spacing_mm"],
            voxel_size_mm=config["voxel_size_mm"],
            band_min_faces=config.get(stage, {}).get("band_min_faces"),
            attempt=attempt,
            input_faces=faces,
            tuning=bone_param("conn_d_target_mm3")(wildcards) is not None,
            bv_tv_target_pct=bone_setting(wildcards, "bv_tv_target_pct"),
            wavelength_mm=bone_param("wavelength_mm")(wildcards),
            volume_fraction=bone_param("volume_fraction")(wildcards),
        )

    return estimate


def runtime_min(stage):
    """runtime (minutes) from the bone's shape.json, grown on each retry (a cluster's wall-time request)."""

    def estimate(wildcards, attempt):
        return estimate_runtime_min(stage, bone_shape_json(wildcards.bone), attempt=attempt)

    return estimate


PER_BONE_STAGES = ("field", "iso", "clip", "repair", "thin", "tune", "assemble", "render", "voxelize", "validate")


def largest_job_mb(wildcards):
    """The largest first-attempt mem_mb of the bone's stages (its field job checks it against the budget)."""
    return max(mem_mb(stage)(wildcards, 1) for stage in PER_BONE_STAGES)


def mem_budget_mb(wildcards):
    """The most one job may ask for (MB): config mem_budget_mb, else --resources mem_mb, else this
    machine's memory where jobs run here; 0 (no check) for a cluster without mem_budget_mb."""
    if config["mem_budget_mb"]:
        return config["mem_budget_mb"]
    given = workflow.global_resources.get("mem_mb")
    given = getattr(given, "value", given)
    if isinstance(given, int) and given > 0:
        return given
    if workflow.local_exec:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2**20
    return 0


def job_mem_mb(mb):
    """mem_mb where the need does not grow with the bone (``mb``), plus the job's own, grown on each retry."""

    def estimate(wildcards, attempt):
        return (mb + JOB_OVERHEAD_MB) * attempt

    return estimate


CALIBRATED_TYPES = config["calibrate"]["types"] or [t for t in bone_types() if t != "default"]


def calibration_settings(wildcards=None):
    """What the calibrate stage needs from the config, as one JSON argument."""
    keys = ("field", "clip", "thin", "calibrate", "seed", "cortical_thickness_mm")
    return json.dumps(
        {k: config[k] for k in keys}
        | {
            "bone_types": CALIBRATED_TYPES,
            "margin_mm": config["tune"]["margin_mm"],
            "thickness_target_mm": config["bone_types"]["default"]["thickness_target_mm"],
        }
    )


def bone_outputs(bone):
    names = ("trabecular.ply", "cortical.ply", "bone.ply", "marrow.ply", "labels.nii.gz", "metrics.json")
    return [f"results/{bone}/{n}" for n in names]


def all_outputs():
    out = [o for b in BONES.index for o in bone_outputs(b)]
    out += [f"results/{b}/{n}.png" for b in BONES.index for n in ("cutaway", "thickness")]
    return (
        out
        + [
            "results/morphometry.csv",
            "results/validation.csv",
            "results/validation.md",
            "results/benchmarks.csv",
            "results/torso.png",
            "results/thickness_histograms.png",
            "results/benchmarks.png",
        ]
        + (
            ["results/density_scan/density_scan.csv", "results/density_scan/density_scan.png"]
            if config["density_scan"]
            else []
        )
    )


CT = config["ct"]


def ct_bone_images(bone):
    """One bone's CT images, every system and recon."""
    return expand(
        "results/ct/{bone}/{system}_{recon}.nii.gz",
        bone=bone,
        system=list(CT["systems"]),
        recon=list(CT["recons"]),
    )


def ct_images(wildcards):
    """The pilot's images; checked only when the target is asked for (the bones must be in the sheet)."""
    unknown = sorted(set(CT["bones"]) - set(BONES.index))
    if unknown:
        raise ValueError(f"config ct.bones: not in the bone sheet: {unknown}")
    return expand(
        "results/ct/{bone}/{system}_{recon}.nii.gz",
        bone=CT["bones"],
        system=list(CT["systems"]),
        recon=list(CT["recons"]),
    )
