"""``simval bench prediction-sim``: RTMCT (simulator weights) on held-out simulated sequences (seeds never used in
training), per scenario and class minADE_K / minFDE_K at K = 3 / 5 / 10 against constant velocity and best-of-K
constant velocity with sampled headings (the same K), all in the same run. Goal: minADE_5 at least 25 % below
constant velocity for every class, and the same against the sampled-heading baseline reported beside it.

    simval bench prediction-sim --scenarios default street crowd --seeds 20000-20009

``--seeds`` takes ranges and lists (``20000-20009``, ``20000,20005``); seeds below the test base (20000) are those of
the training and validation recordings and are refused unless ``--allow-seen-seeds``. Recordings are cached outside
the repository by default (``$XDG_CACHE_HOME/simval/prediction-sim/SCENARIO/``, else ``~/.cache/...``) and reused.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

NAME = "prediction-sim"
HELP = "RTMCT vs constant velocity per class on held-out simulated sequences"
KS = (3, 5, 10)
GOAL_REDUCTION = 0.25  # minADE_5 at least this much below constant velocity, per class


TEST_SEED_BASE = 20_000  # simval.datasets.trajectories.SPLIT_SEED_BASE["test"]: seeds below it trained the weights


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"20000-20009"``, ``"20000,20005"`` or both (``"20000-20002,20010"``) -> sorted distinct seeds."""
    seeds: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        try:
            lo, _, hi = part.partition("-")
            lo, hi = int(lo), int(hi or lo)  # "-3" fails here: no negative seeds
            if hi < lo:
                raise ValueError
            seeds.update(range(lo, hi + 1))
        except ValueError:
            raise argparse.ArgumentTypeError(f"--seeds: {part!r} is not a seed or a range A-B (A <= B)") from None
    if not seeds:
        raise argparse.ArgumentTypeError(f"--seeds: {text!r} gives no seed")
    return tuple(sorted(seeds))


def default_cache() -> Path:
    import os

    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "simval" / "prediction-sim"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from simval.paths import WEIGHTS_DIR

    p.add_argument("--weights", type=Path, default=WEIGHTS_DIR / "rtmct" / "sim.pt")
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=["default"],
        metavar="NAME",
        help="scenario names in scenes/scenarios/ or paths to scenario files (default: default)",
    )
    p.add_argument(
        "--seeds",
        type=parse_seeds,
        default=parse_seeds(f"{TEST_SEED_BASE}-{TEST_SEED_BASE + 9}"),
        metavar="A-B",
        help=f"held-out seeds, ranges and lists (default {TEST_SEED_BASE}-{TEST_SEED_BASE + 9})",
    )
    p.add_argument("--allow-seen-seeds", action="store_true", help="accept seeds of the training / validation sets")
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help="folder of the recordings (one sub-folder per scenario), made when missing (default: a cache outside "
        "the repository, $XDG_CACHE_HOME/simval/prediction-sim)",
    )
    p.add_argument("--seed", type=int, default=0, help="sampled-heading baseline")
    p.add_argument("--threads", type=int, default=1)


def scenario_path(name: str) -> Path:
    """The scenario file of a ``--scenarios`` entry (``simval.world.scenario.scenario_file``), refused when missing."""
    from simval.paths import SCENARIOS_DIR
    from simval.world.scenario import scenario_file

    path = scenario_file(name)
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml")))
        raise ValueError(f"--scenarios: {name!r} is not a scenario of {SCENARIOS_DIR} ({known}) nor a file")
    return path


def ensure_recordings(folder: Path, scenario: Path, seeds: tuple[int, ...]) -> list[Path]:
    """The truth track recordings of ``scenario`` at ``seeds`` in ``folder`` (recorded when missing, with progress)."""
    from rich.progress import track

    from simval.datasets.trajectories import record_tracks

    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"seed_{seed:05d}.npz" for seed in seeds]
    missing = [(seed, path) for seed, path in zip(seeds, paths, strict=True) if not path.is_file()]
    for seed, path in track(missing, description=f"recording {scenario.stem}", disable=not missing):
        tmp = path.with_suffix(".partial.npz")
        record_tracks(scenario, seed).save(tmp)
        tmp.replace(path)  # a whole file or none
    return paths


def evaluate(model, samples, seed: int) -> dict:
    """RTMCT, constant velocity and sampled-heading constant velocity (max K modes) on ``samples`` -> {name: result}."""
    from perception.prediction.baselines import constant_velocity, constant_velocity_sampled
    from perception.prediction.preprocess import to_world
    from perception.prediction.train import predict_samples
    from simval.metrics.prediction import PredictionEvaluator

    cfg = model.cfg
    labels = np.asarray(cfg.classes)[samples.cls]
    T = cfg.pred_len
    trajs, scores = predict_samples(model, samples)
    cv = constant_velocity(samples.obs, T)
    cvs, cvs_scores = constant_velocity_sampled(samples.obs, T, max(KS), np.random.default_rng(seed))
    gt = to_world(samples.fut.astype(np.float64), samples.origin, samples.angle)
    results = {}
    for name, (t, s) in {
        "rtmct": (trajs, scores),
        "cv": (cv, np.ones((len(samples), 1))),
        "cv_sampled": (cvs, cvs_scores),
    }.items():
        ev = PredictionEvaluator(ks=KS)
        ev.add(to_world(t.astype(np.float64), samples.origin, samples.angle), s, gt, labels, dt=cfg.dt)
        results[name] = ev.result()
    return results


def main(args) -> int:
    import torch

    from perception.prediction.predictor import load_model
    from simval.bench.common import machine_info, print_table, write_json
    from simval.datasets.trajectories import load_samples

    seen = [s for s in args.seeds if s < TEST_SEED_BASE]
    if seen and not args.allow_seen_seeds:
        raise ValueError(
            f"--seeds: {seen[:5]} are below {TEST_SEED_BASE}: seeds of the training / validation recordings; "
            "choose held-out seeds or pass --allow-seen-seeds"
        )
    torch.set_num_threads(args.threads)
    model = load_model(args.weights)
    cfg = model.cfg
    T = cfg.pred_len
    root = args.data if args.data is not None else default_cache()
    rows, out, goal, goal_sampled, raw = [], {}, {}, {}, {}
    for name in args.scenarios:
        scenario = scenario_path(name)
        files = ensure_recordings(root / scenario.stem, scenario, args.seeds)
        samples = load_samples(cfg, files)
        results = evaluate(model, samples, args.seed)
        raw[scenario.stem] = {k: res.to_dict() for k, res in results.items()} | {"samples": len(samples)}
        r, b, bs = results["rtmct"], results["cv"], results["cv_sampled"]
        for c in [cl.name.title() for cl in cfg.classes] + ["all"]:
            if c not in r.scores:
                continue
            cv5, cvs5, ours = b.get(c, T, 5), bs.get(c, T, 5), r.get(c, T, 5)
            reduction, reduction_sampled = 1.0 - ours.min_ade / cv5.min_ade, 1.0 - ours.min_ade / cvs5.min_ade
            row = [scenario.stem, c, cv5.count]
            row += [f"{r.get(c, T, k).min_ade:.3f}/{r.get(c, T, k).min_fde:.3f}" for k in KS]
            row += [f"{cv5.min_ade:.3f}/{cv5.min_fde:.3f}", f"{cvs5.min_ade:.3f}/{cvs5.min_fde:.3f}"]
            row += [f"{100 * reduction:.0f} %", f"{100 * reduction_sampled:.0f} %"]
            rows.append(row)
            if c != "all":
                goal[f"{scenario.stem}/{c}"] = bool(reduction >= GOAL_REDUCTION)
                goal_sampled[f"{scenario.stem}/{c}"] = bool(reduction_sampled >= GOAL_REDUCTION)
            out[f"{scenario.stem}/{c}"] = {
                "minADE_5_reduction_vs_cv": reduction,
                "minADE_5_reduction_vs_cv_sampled": reduction_sampled,
            }
    cols = ["scenario", "class", "samples"] + [f"RTMCT K={k}" for k in KS]
    cols += ["CV", "CV-sampled K=5", "minADE_5 vs CV", "vs CV-sampled"]
    seeds = f"{args.seeds[0]}-{args.seeds[-1]}" if len(args.seeds) > 1 else str(args.seeds[0])
    print_table(
        f"Held-out simulated sequences (seeds {seeds}, {len(args.seeds)} per scenario), minADE/minFDE in m over "
        f"{T * cfg.dt:.1f} s",
        cols,
        rows,
        width=220,
    )
    print(f"minADE_5 >= {GOAL_REDUCTION:.0%} below CV for every class: {all(goal.values())} ({goal})")
    print(f"... and below sampled-heading CV (K=5): {all(goal_sampled.values())} ({goal_sampled})")
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "machine": machine_info(),
            "weights": str(args.weights),
            "data": str(root),
            "scenarios": list(args.scenarios),
            "seeds": list(args.seeds),
            "results": raw,
            "summary": out,
            "goal": goal,
            "goal_vs_cv_sampled": goal_sampled,
        },
    )
    return 0
