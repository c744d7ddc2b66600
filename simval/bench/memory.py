"""``simval bench memory``: resident memory of a long closed-loop run with the rerun recording on.

The loop of ``simval run`` (oracle perception by default, LiDAR and the periodic camera, the built-in planner) runs
``--frames`` sensor frames of a scenario, the robot kept going past its goal and the scenario past its duration
(``stop_at_goal`` off), each frame logged by the ``simval.record.Recorder`` to an ``.rrd`` file in a temporary
folder; then the run is scored and its report written, as ``simval run`` does. The table gives the process's RSS
(``/proc/self/status`` VmRSS) after the first ``--warmup`` frames (300: every buffer, cache and lazy import is in
place by then), every ``--every`` frames and at the end of the loop, the growth per 1000 frames after the warm-up,
that growth projected to a 10,000-frame run (goal: < 50 MB), the RSS after scoring and the peak RSS.
"""

from __future__ import annotations

import resource
import tempfile
import time
from pathlib import Path

NAME = "memory"
HELP = "RSS of a long closed-loop run with recording (goal: a 10,000-frame run grows < 50 MB after 300 frames)"
GOAL_MB = 50.0  # MB of growth after the warm-up frames, over a run of GOAL_FRAMES
GOAL_FRAMES = 10_000


def add_arguments(p) -> None:
    p.add_argument("--frames", type=int, default=GOAL_FRAMES, help=f"sensor frames to run (default {GOAL_FRAMES})")
    p.add_argument("--warmup", type=int, default=300, help="frames before the baseline RSS is taken (default 300)")
    p.add_argument("--every", type=int, default=1000, help="frames between RSS samples (default 1000)")
    p.add_argument("--scenario", default="default", help="scenario name or TOML path (default: default)")
    p.add_argument("--perception", default="oracle", choices=("oracle", "noisy-oracle"), help="perception mode")
    p.add_argument("--no-record", action="store_true", help="run without the rerun recording (for comparison)")
    p.add_argument("--keep", type=Path, default=None, metavar="DIR", help="write the recording and report here")


def rss_mb() -> float:
    """Resident set size of this process now, MB (``VmRSS``; the peak where /proc is missing)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return peak_rss_mb()


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def measure(args, out: Path) -> dict:
    from perception.pipeline import PerceptionMode, PipelineConfig
    from simval.loop import ClosedLoop, LoopConfig
    from simval.record import Recorder
    from simval.report import score_run, write_report
    from simval.world import load_scenario

    scenario = load_scenario(args.scenario)
    cfg = LoopConfig(
        perception=PipelineConfig(mode=PerceptionMode.parse(args.perception)), frames=args.frames, stop_at_goal=False
    )
    samples: list[tuple[int, float, float]] = []  # (frames, RSS MB, wall s)
    t0 = time.perf_counter()
    with ClosedLoop(scenario, cfg) as loop:
        recorder = None if args.no_record else Recorder(out / "recording.rrd", loop.world)
        while not loop.done:
            rec = loop.step()
            if recorder is not None:
                recorder(rec, loop.last_frame)
            n = len(loop.records)
            if n == args.warmup or (n > args.warmup and n % args.every == 0):
                samples.append((n, rss_mb(), time.perf_counter() - t0))
                print(f"  {n} frames: RSS {samples[-1][1]:.1f} MB, {samples[-1][2]:.0f} s", flush=True)
        end = (len(loop.records), rss_mb(), time.perf_counter() - t0)  # before the renderers and the stream close
        if recorder is not None:
            recorder.close()
        result = loop.result(end[2])
    if not samples or samples[-1][0] != end[0]:
        samples.append(end)
    scores = score_run(result)
    write_report(out, result, scores, [])
    scored = rss_mb()
    base = next((s for s in samples if s[0] == args.warmup), samples[0])
    span = end[0] - base[0]
    per_1000 = (end[1] - base[1]) / span * 1000.0 if span > 0 else float("nan")
    return {
        "scenario": scenario.name,
        "perception": args.perception,
        "record": not args.no_record,
        "frames": end[0],
        "warmup_frames": base[0],
        "rss_warmup_mb": base[1],
        "rss_end_mb": end[1],
        "growth_mb": end[1] - base[1],
        "growth_per_1000_frames_mb": per_1000,
        "projected_growth_10k_mb": per_1000 * (GOAL_FRAMES - base[0]) / 1000.0,
        "rss_after_scoring_mb": scored,
        "peak_rss_mb": peak_rss_mb(),
        "recording_mb": (out / "recording.rrd").stat().st_size / 1e6 if not args.no_record else 0.0,
        "frames_per_s": end[0] / end[2] if end[2] > 0 else float("nan"),
        "samples": [{"frames": n, "rss_mb": r, "wall_s": w} for n, r, w in samples],
    }


def main(args) -> int:
    from simval.bench.common import machine_info, print_table, write_json

    if args.frames < 1 or args.warmup < 1 or args.every < 1 or args.warmup > args.frames:
        raise ValueError("--frames, --warmup and --every must be >= 1, and --warmup <= --frames")
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
        r = measure(args, args.keep)
    else:
        with tempfile.TemporaryDirectory(prefix="simval-bench-memory-") as tmp:
            r = measure(args, Path(tmp))
    print_table(
        f"RSS of a closed-loop run ({r['scenario']}, {r['perception']}, recording {'on' if r['record'] else 'off'})",
        ("frames", "RSS MB", "wall s"),
        [(s["frames"], s["rss_mb"], s["wall_s"]) for s in r["samples"]],
    )
    ok = r["projected_growth_10k_mb"] < GOAL_MB
    print_table(
        "memory growth after the warm-up",
        ("", "value"),
        [
            ("frames run / warm-up", f"{r['frames']} / {r['warmup_frames']}"),
            ("RSS after warm-up / at the end, MB", f"{r['rss_warmup_mb']:.1f} / {r['rss_end_mb']:.1f}"),
            ("growth per 1000 frames, MB", r["growth_per_1000_frames_mb"]),
            (
                f"projected growth over {GOAL_FRAMES} frames, MB (goal < {GOAL_MB:.0f})",
                f"{r['projected_growth_10k_mb']:.1f} ({'met' if ok else 'NOT met'})",
            ),
            ("RSS after scoring and the report, MB", r["rss_after_scoring_mb"]),
            ("peak RSS, MB", r["peak_rss_mb"]),
            ("recording size, MB", r["recording_mb"]),
            ("frames per second", r["frames_per_s"]),
        ],
    )
    write_json(args.json, {"benchmark": NAME, "machine": machine_info(), "goal_mb": GOAL_MB, **r})
    return 0
