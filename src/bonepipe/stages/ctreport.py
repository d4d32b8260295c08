"""Stage ctreport: the pilot's table and figures (:func:`ct_report`).

``image_vs_truth.csv`` joins every bone's image morphometry (stage ctmorph)
with each system's MTF50 and MTF10 per reconstruction (stage ctsim); the
panel figure shows the same slice for each system and reconstruction beside
the ground truth (as the reference paper's Fig. 8), and the MTF figure each
system's curves.
"""

from __future__ import annotations

import logging
import os

import numpy as np
import pandas as pd

log = logging.getLogger("bonepipe")

# the display window: struts finer than the resolution read a few hundred HU, cortex-like bone ~1,600
WINDOW_HU = (-200, 1000)


def ct_report(
    morphometry: list[pd.DataFrame],
    scans: list[dict],
    panels: dict[str, dict],
    *,
    table_path: str | os.PathLike,
    panel_png: str | os.PathLike,
    mtf_png: str | os.PathLike,
) -> pd.DataFrame:
    """Write the pilot's table and figures.

    Parameters
    ----------
    morphometry : list of DataFrame
        Stage ctmorph's tables (bone, system, recon, metric, image, truth, bias_pct).
    scans : list of dict
        Stage ctsim's summaries, each with ``bone`` added.
    panels : dict
        Bone to stage ctmorph's panel arrays.
    table_path : path-like
        ``image_vs_truth.csv``.
    panel_png, mtf_png : path-like
        The figures.

    Returns
    -------
    DataFrame
        The table written.

    Raises
    ------
    ValueError
        If there is nothing to report.
    """
    from ..io.files import atomic_write

    if not morphometry:
        raise ValueError("ct report: no morphometry tables")
    rows = [pd.concat(morphometry, ignore_index=True)]
    for scan in scans:
        for recon, image in scan["images"].items():
            if "mtf" in image:
                for key in ("mtf50_lp_mm", "mtf10_lp_mm"):
                    rows.append(
                        pd.DataFrame(
                            [
                                {
                                    "bone": scan["bone"],
                                    "system": scan["system"],
                                    "recon": recon,
                                    "metric": key.replace("mtf", "MTF"),
                                    "image": image["mtf"][key],
                                    "truth": np.nan,
                                    "bias_pct": np.nan,
                                }
                            ]
                        )
                    )
    table = pd.concat(rows, ignore_index=True)
    with atomic_write(table_path) as tmp:
        table.to_csv(tmp, index=False, float_format="%.6g")
    _panel_figure(panels, scans, panel_png)
    _mtf_figure(scans, mtf_png)
    return table


def _label(scan: dict, recon: str) -> str:
    image = scan["images"][recon]
    p = scan["protocol"]
    return (
        f"{scan['system']} {recon}: {scan['pixel_mm']} mm pixel, {image['spacing_mm'][2]:.2f} mm slice,\n"
        f"{p['kvp']} kV, {p['mA'] * p['rotation_s']:.0f} mAs, {p['views']} views"
    )


def _panel_figure(panels: dict[str, dict], scans: list[dict], path) -> None:
    """The same slice for every system and reconstruction beside the truth, per bone (the paper's Fig. 8)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.files import atomic_write

    bones = sorted(panels)
    recons = sorted({r for s in scans for r in s["images"]})
    systems = sorted({s["system"] for s in scans})
    fig, axes = plt.subplots(
        len(bones) * len(recons), len(systems) + 1, figsize=(3.2 * (len(systems) + 1), 3.4 * len(bones) * len(recons))
    )
    axes = np.atleast_2d(axes)
    for b, bone in enumerate(bones):
        p = panels[bone]
        extent = p["extent_mm"]
        ext = (extent[0], extent[1], extent[2], extent[3])
        for r, recon in enumerate(recons):
            row = axes[b * len(recons) + r]
            shade = np.choose(np.asarray(p["truth"]) // 2 + (np.asarray(p["truth"]) == 3), [0.0, 1.0, 0.35])
            row[0].imshow(shade.T, origin="lower", extent=ext, cmap="gray", vmin=0, vmax=1)
            row[0].set_title(f"{bone}: truth (trabecular bone white, marrow grey)", fontsize=8)
            for c, system in enumerate(systems, 1):
                key = f"{system}/{recon}"
                scan = next(s for s in scans if s["system"] == system and s["bone"] == bone)
                if key in p:
                    row[c].imshow(
                        p[key].T, origin="lower", extent=ext, cmap="gray", vmin=WINDOW_HU[0], vmax=WINDOW_HU[1]
                    )
                row[c].set_title(_label(scan, recon), fontsize=7)
            for ax in row:
                ax.set_xticks([])
                ax.set_yticks([])
    fig.suptitle(f"CT of the generated bone (window {WINDOW_HU[0]} to {WINDOW_HU[1]} HU), same slice", fontsize=10)
    fig.tight_layout()
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _mtf_figure(scans: list[dict], path) -> None:
    """Each system's MTF per reconstruction, from the phantom's wire."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.files import atomic_write

    recons = sorted({r for s in scans for r in s["images"]})
    fig, axes = plt.subplots(1, len(recons), figsize=(5 * len(recons), 3.8), squeeze=False)
    for ax, recon in zip(axes[0], recons):
        for scan in scans:
            mtf = scan["images"].get(recon, {}).get("mtf")
            if mtf:
                ax.plot(
                    mtf["frequency_lp_mm"],
                    mtf["mtf"],
                    label=f"{scan['bone']} {scan['system']} (MTF10 {mtf['mtf10_lp_mm']:.2f} lp/mm)",
                )
        ax.axhline(0.1, color="0.7", lw=0.8)
        ax.axhline(0.5, color="0.7", lw=0.8)
        ax.set_xlim(0, 6)
        ax.set_ylim(0, 1.1)
        ax.set_xlabel("spatial frequency (lp/mm)")
        ax.set_ylabel("MTF")
        ax.set_title(f"{recon} kernel", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
