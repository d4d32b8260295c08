import sys
# Bone sheet, paths and resource functions (wiring only; logic lives in src/bonepipe).
import json
import os
from types import SimpleNamespace

import pandas as pd


BONE_TYPES = ("vertebra", "rib", "sternum", "clavicle", "scapula")
SRC = os.path.join(workflow.basedir, "src")
# the package is run from the source tree, so the same rules work in a venv and in the conda env
BONEPIPE = f"PYTHONPATH={SRC}${{PYTHONPATH:+:$PYTHONPATH}} python -m bonepipe.cli"
if SRC not in sys.path:
    sys.path.insert(0, SRC)
from bonepipe.resources import estimate_mem_mb, ply_face_count  # numpy only: cheap to import here


def workflow_path(path):
    """A relative path from the config: the working directory first, then the workflow's."""
    if os.path.isabs(path) or os.path.exists(path):
        return path
    return os.path.join(workflow.basedir, path)


def load_bone_sheet():
    path = workflow_path(config["bone_sheet"])
    sheet = pd.read_csv(path, sep="\t", dtype=str, comment="#").fillna("")
    missing = {"name", "type", "path", "units"} - set(sheet.columns)
    if missing:
        raise ValueError(f"bone sheet {path}: missing columns {sorted(missing)}")
    bad = sheet.loc[~sheet["type"].isin(BONE_TYPES), "name"].tolist()
    if bad:
        raise ValueError(f"bone sheet {path}: unknown type for {bad} (use {', '.join(BONE_TYPES)})")
    bad = sheet.loc[~sheet["units"].isin(["mm", "m"]), "name"].tolist()
    if bad:
        raise ValueError(f"bone sheet {path}: units must be mm or m for {bad}")
    if sheet["name"].duplicated().any():
        raise ValueError(f"bone sheet {path}: duplicate names {sheet.loc[sheet['name'].duplicated(), 'name'].tolist()}")
    if config.get("include"):
        unknown = sorted(set(config["include"]) - set(sheet["name"]))
        if unknown:
            raise ValueError(f"config include: bones not in the sheet: {unknown}")
        sheet = sheet[sheet["name"].isin(config["include"])]
    return sheet.set_index("name", drop=False)


BONES = load_bone_sheet()


wildcard_constraints:
    bone="|".join(BONES.index),


def bone_source(wildcards):
    row = BONES.loc[wildcards.bone]
    if row["path"] == "builtin":
        return f"resources/bones/{wildcards.bone}.stl"
    return workflow_path(row["path"])


def bone_units(wildcards):
    row = BONES.loc[wildcards.bone]
    return "mm" if row["path"] == "builtin" else row["units"]


def bone_params(wildcards):
    """Per-type settings, with the defaults under bone_types.default."""
    types = config["bone_types"]
    merged = dict(types.get("default", {}))
    merged.update(types.get(BONES.loc[wildcards.bone, "type"], {}))
    return merged


def bone_param(key):
    return lambda wildcards: bone_params(wildcards)[key]


def optional_flag(flag, key):
    def value(wildcards):
        v = bone_params(wildcards).get(key)
        return "" if v is None else f"{flag} {v}"

    return value


# the surface whose face count picks the Boolean path of clip and assemble (whole or band)
BOOLEAN_SURFACE = {"clip": "results/{bone}/work/iso.ply", "assemble": "results/{bone}/work/thinned.ply"}


def mem_mb(stage):
    """mem_mb from the bone's size (prepare.json; for clip and assemble also the face count
    of the surface they cut, once it exists), grown on each retry."""

    def estimate(wildcards, attempt):
        info_path = f"results/{wildcards.bone}/work/prepare.json"
        if stage == "prepare" or not os.path.exists(info_path):
            return 2000 * attempt
        with open(info_path) as fh:
            info = json.load(fh)
        surface = BOOLEAN_SURFACE.get(stage, "").format(bone=wildcards.bone)
        faces = ply_face_count(surface) if surface and os.path.exists(surface) else None
        return estimate_mem_mb(
            stage, info, 1.0 / config["field"]["samples_per_mm"], config["thin"]["spacing_mm"],
            config["voxel_size_mm"], attempt, input_faces=faces,
        )

    return estimate


def largest_mem_mb(stage):
    """mem_mb for a job over every bone in turn: the largest bone's estimate for ``stage``."""

    def estimate(wildcards, attempt):
        return max([mem_mb(stage)(SimpleNamespace(bone=b), attempt) for b in BONES.index] + [2000 * attempt])

    return estimate


def bone_outputs(bone):
    names = ("trabecular.ply", "cortical.ply", "bone.ply", "marrow.ply", "labels.nii.gz", "metrics.json")
    return [f"results/{bone}/{n}" for n in names]


def all_outputs():
    out = [o for b in BONES.index for o in bone_outputs(b)]
    out += [f"results/{b}/{n}.png" for b in BONES.index for n in ("cutaway", "thickness")]
    return out + ["results/morphometry.csv", "results/validation.csv", "results/validation.md",
                  "results/benchmarks.csv", "results/torso.png", "results/thickness_histograms.png",
                  "results/benchmarks.png"]
