"""Stage figures: the whole torso (like Fig. 5), the Tb.Th / Tb.Sp histograms and the
benchmark plot (:func:`make_figures`)."""

from __future__ import annotations

import os

import pandas as pd

from ..plotting import plot_benchmarks, plot_length_histograms, render_torso


def make_figures(
    metrics: list[dict],
    targets: dict,
    preview_paths: dict[str, str],
    benchmarks: pd.DataFrame,
    *,
    histograms_path: str | os.PathLike,
    torso_path: str | os.PathLike,
    benchmark_plot_path: str | os.PathLike,
    axes: dict[str, str] | None = None,
) -> None:
    """Draw the whole build's figures.

    Parameters
    ----------
    metrics : list of dict
        Every bone's ``metrics.json``.
    targets : dict
        ``config/targets.yaml`` (the ranges shaded in the histograms).
    preview_paths : dict
        Bone name -> its ``trabecular_preview.ply``, the display copy of its
        trabecular surface that the render stage writes (drawn as it is).
    benchmarks : DataFrame
        ``results/benchmarks.csv``.
    histograms_path, torso_path, benchmark_plot_path : path-like
        The PNG files to write.
    axes : dict of str to str, optional
        Bone name -> the orientation code of its frame
        (:func:`bonepipe.io.nifti.ras_matrix`); a bone left out is LAS+.
    """
    plot_length_histograms(metrics, targets, histograms_path)
    render_torso(preview_paths, torso_path, max_faces_per_bone=None, axes=axes)
    plot_benchmarks(benchmarks, benchmark_plot_path)
