"""Two planners of one sweep, paired on the same episodes (``simval.sweep.paired``): B minus A of the success and
collision rates (McNemar p, paired bootstrap 95 % interval), of the mean discomfort time and the median minimum
separation, per scenario family and over all; a table on the terminal and, with ``--json``, a file.

    .venv/bin/python scripts/compare_planners.py runs/sweeps/baselines \\
        simval.planner:ConstantVelocityPlanner simval.planner:SamplingPlanner --json docs/figures/rtmct_vs_cv.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    from simval.bench.common import print_table
    from simval.sweep.paired import paired_differences
    from simval.sweep.store import read_table

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", type=Path, help="a sweep folder (simval sweep SPEC --out DIR)")
    p.add_argument("a", help="planner A (the baseline), as in the sweep's planner column")
    p.add_argument("b", help="planner B")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    diffs = paired_differences(read_table(args.sweep), args.a, args.b)
    rows = [
        (
            d.family,
            d.what,
            d.n,
            f"{d.a:.3f}",
            f"{d.b:.3f}",
            f"{d.diff:+.3f}",
            f"[{d.ci95[0]:+.3f}, {d.ci95[1]:+.3f}]",
            "" if d.p_value != d.p_value else f"{d.p_value:.3f}",
        )
        for d in diffs
    ]
    print_table(
        f"B - A, paired: A = {args.a}, B = {args.b}",
        ("family", "what", "pairs", "A", "B", "B - A", "95 % CI", "McNemar p"),
        rows,
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {
                    "sweep": str(args.sweep),
                    "a": args.a,
                    "b": args.b,
                    "differences": [dataclasses.asdict(d) for d in diffs],
                },
                indent=2,
            )
            + "\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
