"""Compare two results trees file by file: are the outputs byte-identical?

    python bench/compare_results.py RESULTS_A RESULTS_B [--suffix .ply .nii.gz metrics.json]

Every file under either tree whose name ends with one of the suffixes
(default: the meshes, the label volumes and the metrics) is compared by its
bytes; the files that differ or exist on one side only are listed, then one
line ``identical=<n> differ=<m>`` (m counts one-sided files too). Exit status
1 if any differ.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path


def digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def compare(a: Path, b: Path, suffixes: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """Relative paths of the files that are identical, and of those that differ or are one-sided."""

    def files(root: Path) -> set[str]:
        return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and p.name.endswith(suffixes)}

    same, differ = [], []
    for rel in sorted(files(a) | files(b)):
        pa, pb = a / rel, b / rel
        if pa.is_file() and pb.is_file() and digest(pa) == digest(pb):
            same.append(rel)
        else:
            differ.append(rel)
    return same, differ


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--suffix", nargs="+", default=[".ply", ".nii.gz", "metrics.json"])
    args = p.parse_args(argv)
    same, differ = compare(args.a, args.b, tuple(args.suffix))
    for rel in differ:
        print(f"differ: {rel}")
    print(f"identical={len(same)} differ={len(differ)}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
