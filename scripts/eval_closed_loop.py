"""The closed loop with the shipped UniMT (``--perception full``) beside ``oracle`` on the issue's scenarios and seeds:
success, collisions, goal reached, minimum clearance, MOTA, detection mAP, per run and summed per mode.

    .venv/bin/python scripts/eval_closed_loop.py [--scenarios default crowd street] [--seeds 1 2 3] [--workers 2]
        [--out runs/closed_loop] [--json docs/figures/closed_loop_full.json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KEYS = (
    "nav.success",
    "nav.reached_goal",
    "nav.collisions",
    "nav.min_separation",
    "trk.MOTA",
    "det.mAP",
    "det.centre_mAP",
    "lat.detect_ms",
    "lat.loop_fps",
)


def _one(task: tuple[str, int, str, str]) -> dict:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(ROOT))
    import torch

    torch.set_num_threads(1)
    from simval.commands.run import run_and_report
    from simval.world import load_scenario

    scenario, seed, mode, out = task
    run_and_report(load_scenario(scenario), None, Path(out), seed=seed, progress=False, perception=mode)
    report = json.loads((Path(out) / "report.json").read_text())
    return {
        "scenario": scenario,
        "seed": seed,
        "mode": mode,
        "out": out,
        **{k: report["metrics"].get(k, float("nan")) for k in KEYS},
        "notes": report["notes"],
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenarios", nargs="+", default=["default", "crowd", "street"])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--modes", nargs="+", default=["oracle", "full"])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "runs/closed_loop")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    tasks = [
        (s, seed, m, str(args.out / f"{s}-s{seed}-{m}"))
        for s in args.scenarios
        for seed in args.seeds
        for m in args.modes
    ]
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = pool.map(_one, tasks, chunksize=1)
    sys.path.insert(0, str(ROOT))
    from simval.bench.common import cpu_model, print_table

    cols = ["scenario", "seed", "mode"] + [k.split(".", 1)[1] for k in KEYS]
    print_table(
        "closed loop: oracle vs full perception",
        cols,
        [[r["scenario"], r["seed"], r["mode"]] + [round(float(r[k]), 3) for k in KEYS] for r in rows],
        width=170,
    )
    totals = {}
    for m in args.modes:
        sel = [r for r in rows if r["mode"] == m]
        totals[m] = {
            "runs": len(sel),
            "successes": sum(r["nav.success"] > 0 for r in sel),
            "goals_reached": sum(r["nav.reached_goal"] > 0 for r in sel),
            "collisions": sum(int(r["nav.collisions"]) for r in sel),
        }
        print(m, totals[m])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps({"cpu": cpu_model(), "runs": rows, "totals": totals}, indent=2, default=float) + "\n"
        )
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
