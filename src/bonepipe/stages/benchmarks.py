"""Stage benchmarks: every job's time, sampled and logged peak memory beside its ``mem_mb``
estimate, ``results/benchmarks.csv`` (:func:`benchmark_table`)."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from ..io.files import read_json
from ..logs import logged_peak_mb
from ..resources.inputs import recorded_input_faces
from ..resources.model import MODELLED_STAGES, estimate_mem_mb

COLUMNS = ["bone", "rule", "s", "max_rss_mb", "peak_rss_mb", "mem_mb_estimate"]


def benchmark_table(
    benchmark_dir: str | os.PathLike,
    results_dir: str | os.PathLike,
    logs_dir: str | os.PathLike,
    *,
    field_spacing_mm: float,
    thin_spacing_mm: float,
    voxel_size_mm: float,
    band_min_faces: dict[str, int],
) -> pd.DataFrame:
    """One row per job: ``bone``, ``rule``, ``s``, ``max_rss_mb``, ``peak_rss_mb``, ``mem_mb_estimate``.

    Parameters
    ----------
    benchmark_dir : path-like
        Snakemake's ``benchmark:`` files, ``{bone}/{rule}.tsv``.
    results_dir : path-like
        The results tree (each bone's ``work/shape.json`` feeds the estimate).
    logs_dir : path-like
        The rules' logs, ``{bone}/{rule}.log``, whose last line gives the peak
        (snakemake samples memory every 30 s after a job's first 15 s and can
        miss it).
    field_spacing_mm, thin_spacing_mm, voxel_size_mm : float
        The grids the estimate assumes (mm).
    band_min_faces : dict
        ``{"clip": n, "assemble": n}``: the Boolean band thresholds.

    Returns
    -------
    DataFrame
        ``mem_mb_estimate`` is what the rule reserved on its first attempt:
        the model's estimate from ``shape.json`` and, where a summary records
        it, the face count of the job's mesh input
        (:func:`bonepipe.resources.inputs.recorded_input_faces`).
    """
    rows = []
    for p in sorted(Path(benchmark_dir).glob("*/*.tsv")):
        t = pd.read_csv(p, sep="\t")
        bone, rule = p.parent.name, p.stem
        work = Path(results_dir) / bone / "work"
        estimate = float("nan")
        if (work / "shape.json").exists() and rule in MODELLED_STAGES:
            estimate = estimate_mem_mb(
                rule,
                read_json(work / "shape.json"),
                field_spacing_mm=field_spacing_mm,
                thin_spacing_mm=thin_spacing_mm,
                voxel_size_mm=voxel_size_mm,
                band_min_faces=band_min_faces.get(rule),
                input_faces=recorded_input_faces(work, rule),
            )
        rows.append(
            {
                "bone": bone,
                "rule": rule,
                "s": float(t["s"].iloc[-1]),
                "max_rss_mb": float(t["max_rss"].iloc[-1]) if "max_rss" in t else float("nan"),
                "peak_rss_mb": logged_peak_mb(Path(logs_dir) / bone / f"{rule}.log"),
                "mem_mb_estimate": estimate,
            }
        )
    return pd.DataFrame(rows, columns=COLUMNS)
