"""Benchmark: the validate stage of a finished bone, a baseline commit against this tree, side by side.

Runs the validate CLI on the outputs of a finished build (``DIR/results/{bone}``)
with the validate settings of a config file (by default config/validation.yaml:
eight 3 mm cubes at 0.02 mm, the 0.01 mm check, the fabric), first with the
baseline commit's code (a temporary git worktree), then with this tree's, and
then with this tree's and the config's further cubes of the voxel Conn.D
(``validate.n_connectivity_cubes``) and ``--set`` options on top. Prints wall time and peak memory (``/usr/bin/time``) of each
run, the ratios to the baseline, and the metrics that the cubes give (the
0.02 mm means and their cube-to-cube standard errors).

    python bench/validate_cubes.py --baseline COMMIT --from DIR [--bone T6]
                                   [--configfile config/validation.yaml] [--set KEY=VALUE ...]

The baseline and the first run of this tree take the same options, so their
metrics should agree (to round-off where the code changed only how it finds
the cubes' faces).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from _process import baseline_tree, remove_tree, timed_cli  # noqa: E402

from bonepipe.config import with_defaults  # noqa: E402

SHOWN = ("BV/TV_%", "Tb.Th_mm", "Tb.Sp_mm", "Conn.D_mm-3")


def validate_command(bone_dir: Path, bone: str, bone_type: str, options: dict, out: Path) -> list[str]:
    """The validate CLI's arguments for one finished bone and the given validate options."""
    cmd = ["validate", "--bone", bone, "--bone-type", bone_type, "--out", str(out)]
    for name, rel in (
        ("inner", "inner.ply"),
        ("trabecular", "trabecular.ply"),
        ("marrow", "marrow.ply"),
        ("voxel-info", "work/voxelize.json"),
        ("assemble-info", "work/assemble.json"),
        ("labels", "labels.nii.gz"),
        ("waves", "work/waves.npz"),
    ):
        cmd += [f"--{name}", str(bone_dir / rel)]
    for key, value in options.items():
        cmd += [f"--{key.replace('_', '-')}", str(value)]
    return cmd


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", required=True, help="git commit of the baseline code")
    p.add_argument("--from", dest="build", required=True, type=Path, help="a finished build (holds results/)")
    p.add_argument("--bone", default="T6")
    p.add_argument("--bone-type", default="vertebra")
    p.add_argument("--configfile", type=Path, default=ROOT / "config" / "validation.yaml")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="validate options of the last run")
    p.add_argument("--work", type=Path, default=None, help="scratch directory (default: a temporary one)")
    args = p.parse_args()

    bone_dir = (args.build / "results" / args.bone).resolve()
    if not (bone_dir / "metrics.json").exists() and not (bone_dir / "labels.nii.gz").exists():
        raise SystemExit(f"{bone_dir}: not a finished bone (no labels.nii.gz)")
    base = yaml.safe_load((ROOT / "config" / "config.yaml").read_text()) or {}
    extra = yaml.safe_load(args.configfile.read_text()) or {}
    base.setdefault("validate", {}).update(extra.get("validate", {}))
    config = with_defaults(base)
    v = config["validate"]
    options = {
        "sdf_rays": v["sdf_rays"],
        "sdf_sample_mm": v["sdf_sample_mm"],
        "n_subvolumes": v["n_subvolumes"],
        "subvolume_mm": v["subvolume_mm"],
        "subvolume_voxel_mm": v["subvolume_voxel_mm"],
        "sample_mm": v["sample_mm"],
        "margin_mm": config["tune"]["margin_mm"],
        "check_voxel_mm": v["check_voxel_mm"],
        "check_cube_mm": v["check_cube_mm"],
        "n_fabric_cubes": v["n_fabric_cubes"],
        "fabric_cube_mm": v["fabric_cube_mm"],
        "fabric_voxel_mm": v["fabric_voxel_mm"],
        "seed": config["seed"],
    }
    # the first run of this tree takes the baseline's options (no option the baseline lacks: 0 further
    # connectivity cubes); the last the config's own with --set on top
    same = options | {"n_connectivity_cubes": 0}
    own = options | {"n_connectivity_cubes": v["n_connectivity_cubes"]} | dict(item.split("=", 1) for item in args.set)

    work = Path(args.work or tempfile.mkdtemp(prefix="bonepipe-validate-"))
    work.mkdir(parents=True, exist_ok=True)
    tree = baseline_tree(ROOT, work, args.baseline)
    runs = [("baseline", tree / "src", options), ("this tree", ROOT / "src", same)]
    if own != same:
        runs.append((f"this tree, {own['n_connectivity_cubes']} Conn.D cubes", ROOT / "src", own))
    rows = []
    try:
        for i, (name, src, opts) in enumerate(runs):
            out = work / f"metrics_{i}.json"
            wall, peak = timed_cli(
                validate_command(bone_dir, args.bone, args.bone_type, opts, out), src, work / f"v{i}.log"
            )
            fine = json.loads(out.read_text())["voxel"].get(f"{v['subvolume_voxel_mm']:g}mm", {})
            rows.append((name, wall, peak, fine))
            print(f"{name}: {wall:.1f} s, peak {peak:.0f} MB", flush=True)
    finally:
        remove_tree(ROOT, tree)
    print(f"\n{args.bone} validate ({args.configfile.name}), baseline {args.baseline}")
    print("| run | s | peak MB | s / baseline | " + " | ".join(SHOWN) + " | Conn.D cubes |")
    print("|---|---|---|---|" + "---|" * (len(SHOWN) + 1))
    for name, wall, peak, fine in rows:
        cells = []
        for key in SHOWN:
            mean, se = fine.get(key, float("nan")), fine.get(f"{key}_se")
            cells.append(f"{mean:.4g}" + (f" (SE {100 * se / mean:.1f} %)" if se is not None and mean else ""))
        n_conn = fine.get("Conn.D_n_cubes", fine.get("n_cubes", 0))
        print(f"| {name} | {wall:.1f} | {peak:.0f} | {wall / rows[0][1]:.2f} | " + " | ".join(cells) + f" | {n_conn} |")


if __name__ == "__main__":
    main()
