"""Record jobs' measured peaks with the bone measures the memory model reads, for its tests.

    python bench/recorded_jobs.py --from DIR [DIR ...] [--peaks-gb tests/data/full_size_peaks.csv]
                                  --out tests/data/recorded_jobs.csv [--append]

``--from``: finished workflow directories; every job of a modelled stage gives
a row with its logged peak (MB), the face count of its mesh input as the
stage summaries record it (:func:`bonepipe.resources.inputs.recorded_input_faces`),
the BV/TV target thin was given (thin.json) and the bone's ``shape.json``. ``--append``: keep the rows already in
``--out`` from other sources (a source is the directory's name).
``--peaks-gb``: a table of peaks in GB per bone and stage for full-size
built-in bones (from earlier runs' logs); each bone's shape is computed here
(prepare and shape stages at scale 1), and the face count is left unknown.
``tests/test_resources.py`` asserts that no estimate falls below its peak.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from bonepipe.logs import logged_peak_mb  # noqa: E402
from bonepipe.resources.inputs import recorded_input_faces  # noqa: E402
from bonepipe.resources.model import MODELLED_STAGES  # noqa: E402


def from_workflow(d: Path) -> list[dict]:
    rows = []
    for tsv in sorted(d.glob("benchmarks/*/*.tsv")):
        bone, stage = tsv.parent.name, tsv.stem
        work = d / "results" / bone / "work"
        if stage not in MODELLED_STAGES or not (work / "shape.json").is_file():
            continue
        peak = logged_peak_mb(d / "logs" / bone / f"{stage}.log")
        sampled = float(pd.read_csv(tsv, sep="\t")["max_rss"].iloc[-1])
        faces = recorded_input_faces(work, stage)
        thin = json.loads((work / "thin.json").read_text()) if (work / "thin.json").is_file() else {}
        rows.append(
            {
                "source": d.name,
                "bone": bone,
                "stage": stage,
                "peak_mb": max(peak, sampled),
                "input_faces": faces,
                "bv_tv_target_pct": (thin.get("bv_tv_target") or {}).get("target_pct"),
                "shape": (work / "shape.json").read_text().replace("\n", " "),
            }
        )
    return rows


def from_peaks_table(path: Path) -> list[dict]:
    from bonepipe.phantom import build_bone
    from bonepipe.resources.shape import bone_shape
    from bonepipe.stages.prepare import prepare_bone

    table = pd.read_csv(path, comment="#")
    shapes = {}
    rows = []
    for _, r in table.iterrows():
        if r["bone"] not in shapes:
            outer, inner, _, _ = prepare_bone(build_bone(r["bone"], 1.0), thickness_mm=0.25, bone=r["bone"])
            shapes[r["bone"]] = json.dumps(bone_shape(outer, inner))
            print(f"{r['bone']}: TV {json.loads(shapes[r['bone']])['tv_mm3']:.0f} mm3", flush=True)
        for stage in table.columns[2:]:
            rows.append(
                {
                    "source": f"full size {r['run']}",
                    "bone": r["bone"],
                    "stage": stage,
                    "peak_mb": 1000.0 * float(r[stage]),
                    "input_faces": None,
                    "bv_tv_target_pct": None,
                    "shape": shapes[r["bone"]],
                }
            )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--from", dest="dirs", nargs="*", type=Path, default=[])
    ap.add_argument("--peaks-gb", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--append", action="store_true", help="keep --out's rows of other sources")
    args = ap.parse_args()
    rows = [row for d in args.dirs for row in from_workflow(d)]
    if args.peaks_gb:
        rows += from_peaks_table(args.peaks_gb)
    df = pd.DataFrame(rows)
    if args.append and args.out.exists():
        old = pd.read_csv(args.out)
        df = pd.concat([old[~old["source"].isin(set(df["source"]))], df], ignore_index=True)
    df["input_faces"] = df["input_faces"].astype("Int64")
    df.to_csv(args.out, index=False)
    print(f"{len(df)} jobs -> {args.out}")


if __name__ == "__main__":
    main()
