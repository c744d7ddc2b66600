"""Tasks of a sweep: one closed-loop episode each, described by plain data (strings, numbers, the scenario document).

A task carries its scenario as the parsed TOML document (a dict), not as an object or a file name, so a worker on
another machine rebuilds the same ``Scenario`` from the task alone; its planner is an import path
(``module:Class`` or ``file.py:Class``) that the worker imports. Nothing callable is shipped.

``Task.task_id`` hashes everything that defines the episode (not its position in the sweep): a resumed or extended
sweep recognises finished tasks by it, and a changed scenario file gives new ids.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass

RECORD_POLICIES = ("failed", "all", "none")  # which episodes keep a rerun recording


@dataclass(frozen=True)
class Task:
    index: int  # position in the sweep's expansion: the row order of the results table
    family: str  # scenario family for the report (a scenario file's name, or a template's family)
    scenario_name: str  # e.g. "crowd" or "crowd[density=1.5,speed_scale=0.8]"
    scenario: dict  # the scenario TOML document (plain data), parsed by the worker
    seed: int
    mode: str  # perception mode: oracle | noisy-oracle | full
    planner: str  # module:Class or path/to/file.py:Class
    frames: int | None = None  # frame limit; None: the scenario's duration
    sensors: bool = False  # LiDAR + camera (needed by 'full'); False: the fast oracle path
    camera_every: int = 10
    record: str = "failed"  # one of RECORD_POLICIES

    @property
    def task_id(self) -> str:
        d = asdict(self)
        del d["index"]
        blob = json.dumps(d, sort_keys=True, separators=(",", ":"), default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> Task:
        return cls(**d)
