"""Train a PPO policy (stable-baselines3) on ``simval/WheelchairCrowd-v0``, with or without the predicted trajectories
in its observation, evaluate it on held-out episodes, and export it as a planner (``simval.planner.agent``).

    .venv/bin/python scripts/train_agent.py --variant prediction --minutes 35 --out runs/agent/prediction
    .venv/bin/python scripts/train_agent.py --variant no_prediction --minutes 35 --out runs/agent/no_prediction
    .venv/bin/python scripts/train_agent.py --variant prediction --out runs/agent/prediction --resume  # go on
    .venv/bin/python scripts/train_agent.py --evaluate runs/agent/prediction/policy.zip --episodes 200
    .venv/bin/python scripts/train_agent.py --ship runs/agent/prediction/policy.zip --name crowd_ppo  # weights/agent

Both variants observe the robot, the goal and the 8 nearest tracks (position, velocity, class); ``prediction`` adds
their 5 predicted modes over 1.2 s and the mode scores (``simval.planner.agent.VARIANTS``). Same reward, same seed,
same budget. Observations are normalised by a running mean and variance (``VecNormalize``), frozen and exported with
the policy. A checkpoint (policy, optimiser, normaliser, step count, wall time) is written atomically every
``--checkpoint-every`` steps and at the end; ``--resume`` continues from it. The budget is ``--timesteps`` or
``--minutes``, whichever comes first. Progress: a bar on the terminal, ``progress.csv`` (stable-baselines3's logger:
returns, losses, learning rate) and ``episodes.csv`` (every training episode's outcome).

Evaluation: ``--episodes`` held-out episodes (environment seeds from 100000 on; training episodes draw theirs from
the training seed's stream), the policy deterministic; success / collision / timeout with Wilson 95 % intervals,
return, time to goal, minimum clearance; written to ``eval.json`` and printed.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

EVAL_SEED = 100_000  # first environment seed of the held-out episodes


def make_env(variant: str, scenario_id: str = "simval/WheelchairCrowd-v0"):
    import gymnasium as gym
    from gymnasium.wrappers import FilterObservation, FlattenObservation

    import simval  # noqa: F401 (registers the ids)
    from simval.planner.agent import VARIANTS

    env = gym.make(scenario_id)
    return FlattenObservation(FilterObservation(env, list(VARIANTS[variant])))


def card_of(variant: str, env) -> dict:
    inner = env.unwrapped
    return {
        "variant": variant,
        "scenario": inner.config.scenario,
        "max_agents": inner.config.max_agents,
        "top_k": inner.config.perception.top_k,
        "pred_len": inner.pipeline.pred_len,
    }


def _save_atomic(save, path: Path) -> None:
    tmp = path.with_name(path.stem + ".partial" + path.suffix)
    save(tmp)
    os.replace(tmp, path)


def export(out: Path, model, vecnorm, card: dict, state: dict) -> None:
    """The checkpoint (resumable) and the planner files: policy.zip, policy.npz (frozen normaliser), policy.json."""
    import numpy as np

    _save_atomic(lambda p: model.save(p), out / "policy.zip")
    _save_atomic(lambda p: vecnorm.save(p), out / "vecnormalize.pkl")
    rms = vecnorm.obs_rms
    _save_atomic(lambda p: np.savez(p, mean=rms.mean, var=rms.var, count=rms.count), out / "policy.npz")
    (out / "policy.json").write_text(json.dumps({**card, **state}, indent=2) + "\n")


class Budget:
    """The training callback: stop at the wall-time budget, checkpoint every N steps, log every episode, and
    advance a progress bar."""

    def __init__(self, out: Path, model, vecnorm, card: dict, minutes: float, total: int, every: int, wall0: float):
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.out, self.model, self.vecnorm, self.card = out, model, vecnorm, card
        self.deadline = time.monotonic() + minutes * 60.0
        self.every, self.total, self.wall0, self.t0 = every, total, wall0, time.monotonic()
        self.next_save = (model.num_timesteps // every + 1) * every
        self.episodes = out / "episodes.csv"
        new = not self.episodes.exists()
        self._ep = open(self.episodes, "a", newline="")  # noqa: SIM115 (closed in close())
        self._csv = csv.writer(self._ep)
        if new:
            self._csv.writerow(["timesteps", "return", "steps", "reached_goal", "collisions", "min_clearance"])
        self.bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        self.task = self.bar.add_task(f"PPO {card['variant']}", total=total, completed=model.num_timesteps)
        self.bar.start()

    def wall(self) -> float:
        return self.wall0 + time.monotonic() - self.t0

    def state(self) -> dict:
        return {"timesteps": int(self.model.num_timesteps), "wall_s": round(self.wall(), 1)}

    def on_step(self, locals_: dict) -> bool:
        n = self.model.num_timesteps
        self.bar.update(self.task, completed=n)
        for info in locals_.get("infos", ()):
            s = info.get("episode_stats")
            if s is not None:
                self._csv.writerow(
                    [
                        n,
                        round(s["reward"], 3),
                        s["steps"],
                        int(s["reached_goal"]),
                        s["collisions"],
                        round(s["min_clearance"], 3),
                    ]
                )
        if n >= self.next_save:
            self._ep.flush()
            export(self.out, self.model, self.vecnorm, self.card, self.state())
            self.next_save += self.every
        return time.monotonic() < self.deadline and n < self.total

    def close(self) -> None:
        self.bar.stop()
        self._ep.close()


def train(args) -> Path:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    venv = DummyVecEnv([lambda: make_env(args.variant)])
    card = card_of(args.variant, venv.envs[0])
    ckpt, norm = out / "policy.zip", out / "vecnormalize.pkl"
    wall0 = 0.0
    if args.resume and ckpt.exists():
        vecnorm = VecNormalize.load(str(norm), venv)
        model = PPO.load(ckpt, env=vecnorm, device="cpu")
        prev = json.loads((out / "policy.json").read_text())
        if prev.get("variant") != args.variant:
            raise SystemExit(f"{out / 'policy.json'}: variant {prev.get('variant')!r}, not {args.variant!r}")
        wall0 = float(prev.get("wall_s", 0.0))
        print(f"resuming {ckpt} at {model.num_timesteps} steps ({wall0 / 60:.1f} min trained)")
    else:
        if ckpt.exists():
            raise SystemExit(f"{ckpt} exists: pass --resume to continue it, or another --out")
        vecnorm = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=args.gamma)
        model = PPO(
            "MlpPolicy",
            vecnorm,
            n_steps=args.n_steps,
            batch_size=256,
            n_epochs=10,
            learning_rate=3e-4,
            gamma=args.gamma,
            gae_lambda=0.95,
            clip_range=0.2,
            ent_coef=0.0,
            policy_kwargs={"net_arch": [64, 64]},
            seed=args.seed,
            device="cpu",
            verbose=0,
        )
        venv.seed(args.seed)
    model.set_logger(configure(str(out), ["csv"]))  # progress.csv: rollout returns, losses, learning rate
    budget = Budget(out, model, vecnorm, card, args.minutes, args.timesteps, args.checkpoint_every, wall0)

    class Hook(BaseCallback):
        def _on_step(self) -> bool:
            return budget.on_step(self.locals)

    try:
        model.learn(
            total_timesteps=max(args.timesteps - model.num_timesteps, 1), callback=Hook(), reset_num_timesteps=False
        )
    finally:
        budget.close()
        export(out, model, vecnorm, card, budget.state())
    print(f"trained {model.num_timesteps} steps in {budget.wall() / 60:.1f} min; policy in {out / 'policy.zip'}")
    return out / "policy.zip"


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def evaluate(policy: Path, episodes: int, seed0: int = EVAL_SEED) -> dict:
    """Held-out episodes of the policy's environment, deterministic actions, the frozen normaliser."""
    import numpy as np
    import torch
    from stable_baselines3 import PPO

    from simval.planner.agent import AgentCard, normalise

    torch.set_num_threads(1)
    card = AgentCard.read(policy.with_suffix(".json"))
    with np.load(policy.with_suffix(".npz")) as z:
        mean, var = z["mean"], z["var"]
    model = PPO.load(policy, device="cpu")
    env = make_env(card.variant)
    rows = []
    t0 = time.perf_counter()
    for i in range(episodes):
        obs, _ = env.reset(seed=seed0 + i)
        done = False
        while not done:
            action, _ = model.predict(normalise(obs, mean, var), deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        s = info["episode_stats"]
        outcome = "collision" if s["collisions"] else ("success" if s["reached_goal"] else "timeout")
        rows.append({"seed": seed0 + i, "outcome": outcome, **s})
        print(f"  episode {i + 1}/{episodes} (seed {seed0 + i}): {outcome}, return {s['reward']:.1f}", flush=True)
    env.close()
    n = len(rows)
    summary = {
        "policy": str(policy),
        "variant": card.variant,
        "episodes": n,
        "seeds": [seed0, seed0 + n - 1],
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    for o in ("success", "collision", "timeout"):
        k = sum(r["outcome"] == o for r in rows)
        lo, hi = wilson(k, n)
        summary[o] = {"rate": k / n, "ci95": [round(lo, 4), round(hi, 4)], "count": k}
    ok = [r for r in rows if r["outcome"] == "success"]
    summary["time_to_goal_s"] = float(np.mean([r["time"] for r in ok])) if ok else None
    summary["return_mean"] = float(np.mean([r["reward"] for r in rows]))
    summary["min_clearance_median_m"] = float(np.median([r["min_clearance"] for r in rows]))
    summary["rows"] = rows
    return summary


def ship(policy: Path, name: str, dest: Path = ROOT / "weights/agent") -> Path:
    """Copy a trained policy (zip, frozen normaliser, card) to ``dest/NAME.*``; the card gains the training run's
    steps and wall time, its held-out evaluation (``eval.json`` beside the policy, without the per-episode rows) and
    the commands that produced it (``command.txt`` beside the policy, written by ``train``)."""
    import shutil

    dest.mkdir(parents=True, exist_ok=True)
    card = json.loads(policy.with_suffix(".json").read_text())
    ev = policy.parent / "eval.json"
    if ev.is_file():
        card["evaluation"] = {k: v for k, v in json.loads(ev.read_text()).items() if k not in ("rows", "policy")}
    cmd = policy.parent / "command.txt"
    if cmd.is_file():
        card["produced_by"] = cmd.read_text().strip().splitlines()
    shutil.copyfile(policy, dest / f"{name}.zip")
    shutil.copyfile(policy.with_suffix(".npz"), dest / f"{name}.npz")
    (dest / f"{name}.json").write_text(json.dumps(card, indent=2) + "\n")
    return dest / f"{name}.zip"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variant", choices=["prediction", "no_prediction"], default="prediction")
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/agent/VARIANT)")
    p.add_argument("--timesteps", type=int, default=1_000_000, help="budget in environment steps")
    p.add_argument("--minutes", type=float, default=120.0, help="budget in wall minutes of this run (default 120)")
    p.add_argument("--checkpoint-every", type=int, default=10_240)
    p.add_argument("--n-steps", type=int, default=1024, help="PPO rollout length")
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--episodes", type=int, default=50, help="held-out evaluation episodes after training")
    p.add_argument("--evaluate", type=Path, default=None, help="only evaluate this policy.zip")
    p.add_argument("--ship", type=Path, default=None, help="copy this policy.zip (with its card) to weights/agent")
    p.add_argument("--name", default="crowd_ppo", help="--ship: the file name under weights/agent")
    args = p.parse_args()
    if args.ship is not None:
        print(f"shipped {ship(args.ship, args.name)}")
        return 0
    if args.evaluate is not None:
        policy = args.evaluate
    else:
        args.out = args.out or ROOT / "runs/agent" / args.variant
        args.out.mkdir(parents=True, exist_ok=True)
        with open(args.out / "command.txt", "a") as f:  # every invocation that trained this run, in order
            f.write(" ".join(["scripts/train_agent.py", *sys.argv[1:]]) + "\n")
        policy = train(args)
    if args.episodes > 0:
        result = evaluate(policy, args.episodes)
        (policy.parent / "eval.json").write_text(json.dumps(result, indent=2) + "\n")
        s, c = result["success"], result["collision"]
        print(
            f"{result['variant']}: success {100 * s['rate']:.1f} % [{100 * s['ci95'][0]:.1f}, "
            f"{100 * s['ci95'][1]:.1f}], collisions {100 * c['rate']:.1f} % over {result['episodes']} held-out "
            f"episodes; {policy.parent / 'eval.json'}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
