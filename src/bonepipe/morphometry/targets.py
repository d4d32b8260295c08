"""Compare model morphometry with the empirical ranges of the reference paper (Tables 2-6).

For each bone type, the mean of each metric over its bones is set beside the
range in ``config/targets.yaml``; outside the range, the percent error is
given as the paper's epsilon: the distance to the nearer bound relative to
that bound.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

# metric -> (candidate columns of morphometry.csv, best first; method label)
METRIC_SOURCES = {
    "BV/TV": (["BV/TV"], "mesh, exact"),
    "BS/TV": (["BS/TV"], "mesh, exact"),
    # the ranges' Conn.D (Odgaard and Gundersen 1993) is the network's handle density in samples
    # away from the wall: the exact interior value; the whole bone's (struts cut at the cortex end
    # open) and the 0.02 mm cubes' voxel value are listed beside
    "Conn.D": (["Conn.D_interior", "Conn.D"], "mesh, exact handle density of the interior (Gauss-Bonnet)"),
    "BS/BV": (["BS/BV"], "mesh, exact"),
    "Tb.Th": (["voxel0.02mm:Tb.Th_mm", "voxel0.1mm:Tb.Th_mm"], "voxel sphere fitting (BoneJ)"),
    "Tb.Sp": (["voxel0.02mm:Tb.Sp_mm", "voxel0.1mm:Tb.Sp_mm"], "voxel sphere fitting (BoneJ)"),
    # beyond the paper's tables: the fabric (mean intercept length) in small cubes
    "DA": (["DA"], "MIL fabric tensor, 1 - smallest / largest eigenvalue (BoneJ Anisotropy)"),
}
UNITS = {"BV/TV": "%", "BS/TV": "mm^-1", "Conn.D": "mm^-3", "BS/BV": "mm^-1", "Tb.Th": "mm", "Tb.Sp": "mm", "DA": "1"}


def epsilon_pct(value: float, low: float, high: float) -> float:
    """Percent error of a value outside [low, high] (0 inside).

    The paper's epsilon: the distance to the nearer bound relative to that
    bound.

    Parameters
    ----------
    value : float
        The model's value.
    low, high : float
        The empirical range (same units as ``value``; nonzero bounds).

    Returns
    -------
    float
        ``100 (low - value) / low`` below the range, ``100 (value - high) / high``
        above it, 0 inside (%).
    """
    if value < low:
        return 100.0 * (low - value) / low
    if value > high:
        return 100.0 * (value - high) / high
    return 0.0


def validation_table(morphometry: pd.DataFrame, targets: dict) -> pd.DataFrame:
    """One row per bone type and metric (plus ``pooled`` over all bones).

    Only the bone types and metrics ``targets`` names are compared; a metric is
    read from the first of its candidate columns (:data:`METRIC_SOURCES`) that
    has a value, and averaged over the bones ignoring NaN. The ``pooled`` row
    uses every bone and is there only if ``targets`` has a ``pooled`` entry.

    Parameters
    ----------
    morphometry : DataFrame
        ``results/morphometry.csv`` (columns ``bone``, ``bone_type``, metrics).
    targets : dict
        ``config/targets.yaml``: ``{bone_type: {metric: {"range": [lo, hi], "source": str}}}``.

    Returns
    -------
    DataFrame
        Columns ``bone_type``, ``metric``, ``model_mean``, ``range_low``,
        ``range_high``, ``inside``, ``epsilon_pct`` (:func:`epsilon_pct`),
        ``n_bones`` (bones with a value), ``units``, ``method``, ``source``.

    Raises
    ------
    ValueError
        If the table has no ``bone_type`` column.

    References
    ----------
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper), Tables 2-6.
    """
    if "bone_type" not in morphometry:
        raise ValueError("morphometry table has no bone_type column")
    groups = [(t, g) for t, g in morphometry.groupby("bone_type")]
    if "pooled" in targets:
        groups.append(("pooled", morphometry))
    rows = []
    for bone_type, g in groups:
        if bone_type not in targets:
            continue
        for metric, (columns, method) in METRIC_SOURCES.items():
            if metric not in targets[bone_type]:
                continue
            column = next((c for c in columns if c in g and g[c].notna().any()), None)
            if column is None:
                continue
            low, high = (float(x) for x in targets[bone_type][metric]["range"])
            mean = float(np.nanmean(g[column].astype(float)))
            eps = epsilon_pct(mean, low, high)
            rows.append(
                {
                    "bone_type": bone_type,
                    "metric": metric,
                    "model_mean": mean,
                    "range_low": low,
                    "range_high": high,
                    "inside": bool(eps == 0.0),
                    "epsilon_pct": eps,
                    "n_bones": int(g[column].notna().sum()),
                    "units": UNITS[metric],
                    "method": method + ("" if column == columns[0] else f" ({column.split(':')[0]})"),
                    "source": targets[bone_type][metric].get("source", ""),
                }
            )
    return pd.DataFrame(
        rows,
        columns=[
            "bone_type",
            "metric",
            "model_mean",
            "range_low",
            "range_high",
            "inside",
            "epsilon_pct",
            "n_bones",
            "units",
            "method",
            "source",
        ],
    )


def validation_markdown(table: pd.DataFrame, morphometry: pd.DataFrame | None = None) -> str:
    """Tables 2-6 style summary: per bone type, model mean vs range and epsilon.

    Parameters
    ----------
    table : DataFrame
        :func:`validation_table`'s result.
    morphometry : DataFrame, optional
        ``results/morphometry.csv``: the whole bone's exact Conn.D (``Conn.D``),
        the 0.02 mm cubes' voxel Conn.D and the reference paper's Table 1
        connectivity (``Conn.D_genus_per_BV``, genus / BV) are listed under
        each type's standard Conn.D (per TV in the interior, what the ranges
        use), labelled, and not counted as cells.

    Returns
    -------
    str
        Markdown: a title, the count of cells inside the ranges, then one
        table per bone type (metric, model mean, empirical range, inside,
        epsilon %, method, source); no trailing newline.
    """
    lines = ["# Validation against the empirical ranges (reference paper, Tables 2-6)", ""]
    inside_total, cells_total = int(table["inside"].sum()), len(table)
    lines.append(f"{inside_total} of {cells_total} cells inside the empirical ranges.")
    lines.append("")
    for bone_type, g in table.groupby("bone_type", sort=False):
        lines.append(f"## {bone_type} ({int(g['n_bones'].max())} bones): {int(g['inside'].sum())}/{len(g)} inside")
        lines.append("")
        lines.append("| metric | model mean | empirical range | inside | epsilon % | method | source |")
        lines.append("|---|---|---|---|---|---|---|")
        for _, r in g.iterrows():
            eps = "" if r["inside"] else f"{r['epsilon_pct']:.1f}"
            lines.append(
                f"| {r['metric']} ({r['units']}) | {r['model_mean']:.3g} | {r['range_low']:g}-{r['range_high']:g} | "
                f"{'yes' if r['inside'] else 'no'} | {eps} | {r['method']} | {r['source']} |"
            )
            if r["metric"] != "Conn.D":
                continue
            for column, label, method in _CONNECTIVITY_BESIDE:
                value = _type_mean(morphometry, bone_type, column)
                if value is None:
                    continue
                se = _type_mean(morphometry, bone_type, f"{column}_se")
                if se is not None and value:
                    method = f"{method}; cube-to-cube SE {100.0 * se / value:.1f} % of the mean (per bone)"
                lines.append(f"| {label} (mm^-3) | {value:.3g} | not a range | | | {method} | |")
        lines.append("")
    return "\n".join(lines)


# listed under each type's Conn.D, labelled and not counted: (column, label, method)
_CONNECTIVITY_BESIDE = (
    ("Conn.D", "Conn.D of the whole bone", "mesh, exact (1 - chi) / TV, no edge correction"),
    ("voxel0.02mm:Conn.D_mm-3", "Conn.D in the 0.02 mm cubes", "voxel, edge-corrected (Odgaard-Gundersen, BoneJ)"),
    (
        "Conn.D_genus_per_BV",
        "Conn.D as the paper's Table 1 (genus / BV)",
        "mesh, exact genus per BV; reference paper, Table 1",
    ),
)


def _type_mean(morphometry: pd.DataFrame | None, bone_type: str, column: str) -> float | None:
    """Mean of a column over a bone type's bones (``pooled``: every bone), None if not recorded."""
    if morphometry is None or column not in morphometry:
        return None
    rows = morphometry if bone_type == "pooled" else morphometry[morphometry["bone_type"] == bone_type]
    values = rows[column].astype(float)
    return float(np.nanmean(values)) if values.notna().any() else None


def load_targets(paths: Sequence[str | os.PathLike]) -> dict:
    """The empirical ranges of several YAML files, each later file's metrics replacing the earlier's.

    Parameters
    ----------
    paths : sequence of path-like
        ``config/targets.yaml`` first, then overrides (a preset's ranges),
        each ``{bone_type: {metric: {"range": [lo, hi], "source": str}}}``.

    Returns
    -------
    dict
        The merged ranges (per bone type, metric by metric).

    Raises
    ------
    ValueError
        If no file is given or one holds no mapping.
    """
    import yaml

    if not paths:
        raise ValueError("no targets file given")
    merged: dict = {}
    for path in paths:
        data = yaml.safe_load(Path(path).read_text())
        if not isinstance(data, dict):
            raise ValueError(f"{path}: not a mapping of bone types to metric ranges")
        for bone_type, metrics in data.items():
            merged.setdefault(bone_type, {}).update(metrics or {})
    return merged
