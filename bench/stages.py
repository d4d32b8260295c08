"""Benchmark: the mesh stages of one bone, this tree against a baseline commit, side by side.

Builds the bone's inputs once (prepare, field, iso, clip with this tree), then
runs repair, thin, assemble, voxelize and validate on the same inputs with the
baseline commit's code (a temporary git worktree) and with this tree, one
after the other, and prints wall time and peak memory (``/usr/bin/time``) of
each and the ratios baseline / this tree.

    python bench/stages.py --baseline COMMIT [--bone rib_L12] [--scale 1.0] [--max-passes 1] [--conn-d-target X]
                           [--floor-s S] [--inputs results/T6] [--baseline-thin sdf_rays=30 sdf_sample_mm=0.1]
                           [--together]

With ``--together`` each stage of the two trees runs at the same time, one
core each, stage by stage. On a machine whose speed drifts (a VM that
reports freed memory to its host re-faults it slowly, and more so the longer
it sat free: docs/performance.md, nineteenth round) one tree after the other
measures the drift as well; side by side, both see the same machine.

With ``--inputs`` the clip inputs are those of a finished ``--notemp``
build (``results/{bone}``), not built again.

With ``--floor-s`` (the bone's floor from bench/floor.py) each stage is also
printed as a multiple of the floor, for both trees.

The bone's structure (field, keep fraction) and every other setting are the
default config's (config/config.yaml over the schema's defaults), so a stage
sees the surfaces the default workflow builds.

A tree that has the tune stage runs it between thin and assemble (without a
target it only measures); the other stage is then absent from the baseline's
rows.

The inputs are built with this tree's CLI (its clip needs --band-min-faces,
so a baseline from before that flag still gets its inputs from this tree).

Both runs see identical inputs, so the outputs differ only where the code
does; the metrics of the two validate runs are printed beside each other.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pandas as pd
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from _process import baseline_tree, remove_tree, timed_cli  # noqa: E402

from bonepipe.config import bone_type_settings, fabric_axis, thin_settings, with_defaults  # noqa: E402

STAGE_ORDER = ("repair", "thin", "tune", "assemble", "voxelize", "validate")


def flags(stage: str, bone: str, **options) -> list[str]:
    """A CLI command line: ``stage --bone BONE --key value ...`` (underscores become dashes; an
    option whose value is None is left out, so the CLI uses its default or does without)."""
    out = [stage, "--bone", bone]
    for key, value in options.items():
        if value is not None:
            out += [f"--{key.replace('_', '-')}", str(value)]
    return out


def accepts(src: Path, stage: str, flag: str) -> bool:
    """Whether the tree's CLI knows ``flag`` for ``stage`` (older commits lack some)."""
    env = dict(os.environ, PYTHONPATH=str(src))
    cmd = [sys.executable, "-m", "bonepipe.cli", stage, "--help"]
    return flag in subprocess.run(cmd, capture_output=True, text=True, env=env).stdout


def link_inputs(bone_dir: Path, d: Path) -> None:
    """The stage inputs from a finished ``--notemp`` build's ``results/{bone}`` (symbolic links)."""
    wanted = {
        "outer.ply": "outer.ply",
        "inner.ply": "inner.ply",
        "anchor.ply": "work/anchor.ply",
        "waves.npz": "work/waves.npz",
        "clipped.ply": "work/clipped.ply",
    }
    for name, rel in wanted.items():
        src = (bone_dir / rel).resolve()
        if not src.exists():
            raise SystemExit(f"{bone_dir}: no {rel} (build the bone with --notemp)")
        (d / name).unlink(missing_ok=True)
        (d / name).symlink_to(src)
    print(f"inputs from {bone_dir}", flush=True)


def build_inputs(args, config: dict, structure: dict, d: Path, now: Path) -> None:
    """prepare, field, iso and clip of the bone with this tree's CLI, into ``d``."""
    b, seed, cone = args.bone, int(config["seed"]), structure["cone_half_angle_deg"]
    print(f"inputs for {b} at scale {args.scale} in {d}", flush=True)
    timed_cli(flags("torso", b, scale=args.scale, out=d / "bone.stl"), now, d / "torso.log")
    timed_cli(
        flags(
            "prepare",
            b,
            mesh=d / "bone.stl",
            units="mm",
            thickness_mm=config["cortical_thickness_mm"],
            outer=d / "outer.ply",
            inner=d / "inner.ply",
            anchor=d / "anchor.ply",
            info=d / "prepare.json",
        )
        + ["--extent-range-mm", *(str(x) for x in structure["extent_range_mm"])],
        now,
        d / "prepare.log",
    )
    timed_cli(
        flags(
            "field",
            b,
            inner=d / "inner.ply",
            seed=seed,
            samples_per_mm=config["field"]["samples_per_mm"],
            buffer_mm=config["field"]["buffer_mm"],
            n_waves=config["field"]["n_waves"],
            volume_fraction=structure["volume_fraction"],
            wavelength_mm=structure["wavelength_mm"],
            spectral_width=structure["spectral_width"],
            threads=1,
            largest_job_mb=0,  # no memory budget check here
            mem_budget_mb=0,
            out=d / "field.npz",
            waves=d / "waves.npz",
            cone_deg=cone,
        ),
        now,
        d / "field.log",
    )
    timed_cli(flags("iso", b, field=d / "field.npz", out=d / "iso.ply"), now, d / "iso.log")
    timed_cli(
        flags(
            "clip",
            b,
            iso=d / "iso.ply",
            anchor=d / "anchor.ply",
            out=d / "clipped.ply",
            info=d / "clip.json",
            band_min_faces=config["clip"]["band_min_faces"],
        ),
        now,
        d / "clip.log",
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", required=True, help="git commit of the baseline code")
    ap.add_argument("--bone", default="rib_L12")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--work", help="working directory (default: a temporary one)")
    ap.add_argument("--max-passes", type=int, default=1, help="thin passes (trees that know --max-passes)")
    ap.add_argument("--thin-spacing-mm", type=float, default=0.07, help="grid of the thinned surface (mm)")
    ap.add_argument("--conn-d-target", type=float, default=None, help="tune's Conn.D target (none: no tuning)")
    ap.add_argument(
        "--floor-s", type=float, default=None, help="the bone's floor (bench/floor.py): print each stage's multiple"
    )
    ap.add_argument(
        "--inputs", type=Path, default=None, help="results/{bone} of a --notemp build: its clip inputs, not built again"
    )
    ap.add_argument(
        "--baseline-thin",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="thin settings for the baseline tree only (its defaults when they changed), e.g. sdf_rays=30",
    )
    ap.add_argument(
        "--together",
        action="store_true",
        help="run each stage of the two trees at once, one core each, instead of one tree after the other",
    )
    args = ap.parse_args()

    work = Path(args.work or tempfile.mkdtemp(prefix="bonepipe-stages-"))
    work.mkdir(parents=True, exist_ok=True)
    base_tree = baseline_tree(ROOT, work, args.baseline)
    trees = {"baseline": base_tree / "src", "this": ROOT / "src"}
    b, d = args.bone, work / "inputs"
    d.mkdir(exist_ok=True)
    now = trees["this"]
    config = with_defaults(yaml.safe_load((ROOT / "config" / "config.yaml").read_text()))
    sheet = pd.read_csv(ROOT / "config" / "torso.tsv", sep="\t", comment="#").set_index("name")
    bone_type = sheet.loc[b, "type"]
    structure = bone_type_settings(config, bone_type)
    seed = int(config["seed"])
    thin_cfgs = {"this": config["thin"], "baseline": dict(config["thin"])}
    for item in args.baseline_thin:
        key, value = item.split("=", 1)
        thin_cfgs["baseline"][key] = yaml.safe_load(value)
    if args.inputs is not None:
        link_inputs(args.inputs, d)
    else:
        build_inputs(args, config, structure, d, now)
    rows, metrics, plans = [], {}, {}
    for name, src in trees.items():
        o = work / name
        o.mkdir(exist_ok=True)
        # flags an older tree's CLI may lack (it then uses its own default)
        band = accepts(src, "assemble", "--band-min-faces")
        sample = accepts(src, "thin", "--sdf-sample-mm")  # the Embree SDF (30 rays), else PyMeshLab's (120)
        passes = accepts(src, "thin", "--max-passes")
        tune = accepts(src, "tune", "--margin-mm")
        thinned = o / ("tuned.ply" if tune else "thinned.ply")
        thin_options = thin_settings(thin_cfgs[name], structure)
        thin_options.update(spacing_mm=args.thin_spacing_mm, max_passes=args.max_passes)
        if not sample:
            thin_options.update(rays=120, sdf_sample_mm=None)
        if not passes:
            thin_options.update(max_passes=None, tolerance=None)
        stages = {
            "repair": flags("repair", b, mesh=d / "clipped.ply", out=o / "repaired.ply", info=o / "repair.json"),
            "thin": flags(
                "thin",
                b,
                mesh=o / "repaired.ply",
                anchor=d / "anchor.ply",
                waves=d / "waves.npz",
                out=o / "thinned.ply",
                info=o / "thin.json",
                threads=1,
                **thin_options,
            ),
            "assemble": flags(
                "assemble",
                b,
                outer=d / "outer.ply",
                inner=d / "inner.ply",
                thinned=thinned,
                cortical=o / "cortical.ply",
                trabecular=o / "trabecular.ply",
                marrow=o / "marrow.ply",
                bone_out=o / "bone.ply",
                info=o / "assemble.json",
                **({"band_min_faces": config["assemble"]["band_min_faces"]} if band else {}),
            ),
            "voxelize": flags(
                "voxelize",
                b,
                outer=d / "outer.ply",
                inner=d / "inner.ply",
                trabecular=o / "trabecular.ply",
                voxel_size_mm=config["voxel_size_mm"],
                out=o / "labels.nii.gz",
                info=o / "voxelize.json",
            ),
            "validate": flags(
                "validate",
                b,
                bone_type=bone_type,
                inner=d / "inner.ply",
                trabecular=o / "trabecular.ply",
                marrow=o / "marrow.ply",
                voxel_info=o / "voxelize.json",
                labels=o / "labels.nii.gz",
                sdf_rays=30,
                n_subvolumes=2,
                subvolume_mm=2,
                subvolume_voxel_mm=0.02,
                seed=seed,
                out=o / "metrics.json",
            ),
        }
        if accepts(src, "voxelize", "--axes"):  # the built-in torso's frame
            stages["voxelize"] += ["--axes", "LAS"]
        if accepts(src, "validate", "--assemble-info"):
            stages["validate"] += ["--assemble-info", str(o / "assemble.json")]
        if accepts(src, "validate", "--sample-mm"):
            stages["validate"] += ["--sample-mm", "4"]
        if accepts(src, "validate", "--margin-mm"):
            stages["validate"] += ["--margin-mm", "0.5", "--check-voxel-mm", "0", "--check-cube-mm", "1"]
        if accepts(src, "validate", "--sdf-sample-mm"):  # before it, every face cast
            stages["validate"] += ["--sdf-sample-mm", str(config["validate"]["sdf_sample_mm"])]
        if accepts(src, "thin", "--most-threads"):  # one core, as the baseline (bench/idle_cores.py: more)
            stages["thin"] += ["--most-threads", "1"]
        if accepts(src, "thin", "--inner"):  # the BV/TV target's TV (read only with a target)
            stages["thin"] += ["--inner", str(d / "inner.ply")]
        val = config["validate"]
        if accepts(src, "validate", "--waves"):  # the frame, and the fabric's cubes
            stages["validate"] += ["--waves", str(d / "waves.npz"), "--n-fabric-cubes", str(val["n_fabric_cubes"])]
            stages["validate"] += ["--fabric-cube-mm", str(val["fabric_cube_mm"])]
            stages["validate"] += ["--fabric-voxel-mm", str(val["fabric_voxel_mm"])]
        if accepts(src, "validate", "--fabric-axis"):
            stages["validate"] += ["--fabric-axis", fabric_axis(structure)]
        if accepts(src, "validate", "--n-connectivity-cubes"):
            stages["validate"] += ["--n-connectivity-cubes", str(val["n_connectivity_cubes"])]
        if tune:  # between thin and assemble
            tune_cmd = flags(
                "tune",
                b,
                mesh=o / "thinned.ply",
                anchor=d / "anchor.ply",
                out=o / "tuned.ply",
                info=o / "tune.json",
                tolerance=0.05,
                max_rounds=8,
                cut_radius_ratio=0.8,
                rays=30,
                cone_deg=120,
                sdf_sample_mm=0.1,
                margin_mm=0.5,
                threads=1,
            )
            if accepts(src, "tune", "--most-threads"):
                tune_cmd += ["--most-threads", "1"]
            if args.conn_d_target is not None:
                tune_cmd += ["--conn-d-target-mm3", str(args.conn_d_target)]
            stages = dict(list(stages.items())[:2] + [("tune", tune_cmd)] + list(stages.items())[2:])
        plans[name] = (src, o, stages)

    def run(name: str, stage: str) -> tuple[float, float, float]:
        src, o, stages = plans[name]
        return timed_cli(stages[stage], src, o / f"{stage}.log", cpu=True)

    # stage by stage, the two trees' jobs at once (one core each: both see the same machine), or
    # one tree after the other
    rounds = (
        [[(name, stage) for name, (_, _, stages) in plans.items() if stage in stages] for stage in STAGE_ORDER]
        if args.together
        else [[(name, stage)] for name, (_, _, stages) in plans.items() for stage in stages]
    )
    with ThreadPoolExecutor(max_workers=2) as pool:
        for jobs in rounds:
            running = [(name, stage, pool.submit(run, name, stage)) for name, stage in jobs]
            for name, stage, job in running:
                s, mb, cpu = job.result()
                rows.append((name, stage, s, mb, cpu))
                print(f"{name:<9}{stage:<10}{s:8.1f} s {mb:8.0f} MB {cpu:8.1f} CPU-s", flush=True)
    for name, (_, o, _) in plans.items():
        metrics[name] = json.loads((o / "metrics.json").read_text())

    head = f"{'x floor':>9}{'x floor':>9}" if args.floor_s else ""
    print(
        f"\n{'stage':<10}{'baseline s':>11}{'this s':>8}{'ratio':>7}{'baseline MB':>13}{'this MB':>9}{'ratio':>7}"
        f"{'baseline CPU-s':>15}{'this CPU-s':>11}{'ratio':>7}{head}"
    )
    tot = {"baseline": 0.0, "this": 0.0}
    tot_cpu = {"baseline": 0.0, "this": 0.0}
    for stage in STAGE_ORDER:
        # a stage one tree lacks (tune in an older baseline) counts as 0 s there
        (s0, m0, c0), (s1, m1, c1) = [
            next(((s, mb, cpu) for (nn, st, s, mb, cpu) in rows if nn == n and st == stage), (0.0, 0.0, 0.0))
            for n in ("baseline", "this")
        ]
        if s0 == s1 == 0:
            continue
        tot["baseline"] += s0
        tot["this"] += s1
        tot_cpu["baseline"] += c0
        tot_cpu["this"] += c1
        ratio = f"{s0 / s1:7.2f}" if s1 else "      -"
        mratio = f"{m0 / m1:7.2f}" if m1 else "      -"
        cratio = f"{c0 / c1:7.2f}" if c1 else "      -"
        floor = f"{s0 / args.floor_s:9.2f}{s1 / args.floor_s:9.2f}" if args.floor_s else ""
        print(f"{stage:<10}{s0:11.1f}{s1:8.1f}{ratio}{m0:13.0f}{m1:9.0f}{mratio}{c0:15.1f}{c1:11.1f}{cratio}{floor}")
    floor = f"{tot['baseline'] / args.floor_s:9.2f}{tot['this'] / args.floor_s:9.2f}" if args.floor_s else ""
    print(
        f"{'total':<10}{tot['baseline']:11.1f}{tot['this']:8.1f}{tot['baseline'] / tot['this']:7.2f}{'':29}"
        f"{tot_cpu['baseline']:15.1f}{tot_cpu['this']:11.1f}{tot_cpu['baseline'] / tot_cpu['this']:7.2f}{floor}"
    )
    print("\nmetric       baseline       this")
    for k in ("BV/TV", "BS/TV", "BS/BV", "Conn.D", "Conn.D_interior", "Tb.Th.SDF", "Tb.Sp.SDF"):
        print(f"{k:<10}{metrics['baseline'].get(k, float('nan')):11.4f}{metrics['this'].get(k, float('nan')):11.4f}")
    th = [metrics[n]["voxel"].get("0.02mm", {}).get("Tb.Th_mm", float("nan")) for n in ("baseline", "this")]
    print(f"{'Tb.Th 0.02':<10}{th[0]:11.4f}{th[1]:11.4f}")
    print(f"time_ratio={tot['baseline'] / tot['this']:.2f} cpu_ratio={tot_cpu['baseline'] / tot_cpu['this']:.2f}")
    if not args.work:
        remove_tree(ROOT, base_tree)


if __name__ == "__main__":
    main()
