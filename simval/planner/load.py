"""Planners named on the command line or in a sweep spec: ``module:Class`` or ``path/to/file.py:Class``.

The name is an import path (as gymnasium's ``entry_point``), not a key in a registry: ``simval.planner:SamplingPlanner``
is the built-in planner, ``my_pkg.nav:Orca`` a planner of an installed package, ``planners/orca.py:Orca`` a file.
The class is built with no arguments and must have ``reset(scenario, seed)`` and ``plan(observation)``.
``agent:PATH.zip`` is a trained policy (``simval.planner.agent.AgentPlanner``, ``scripts/train_agent.py``).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from simval.planner.api import AGENT_PREFIX, Planner

DEFAULT_PLANNER = "simval.planner:SamplingPlanner"


def _agent_path(spec: str) -> Path | None:
    """PATH of an ``agent:PATH`` spec, else None."""
    return Path(spec[len(AGENT_PREFIX) :]) if spec.startswith(AGENT_PREFIX) else None


def _split(spec: str) -> tuple[str, str]:
    where, sep, name = spec.rpartition(":")
    if not sep or not where or not name.isidentifier():
        raise ValueError(f"planner {spec!r}: expected module:Class or path/to/file.py:Class")
    return where, name


def _module_from_file(path: Path, spec: str):
    if not path.is_file():
        raise ValueError(f"planner {spec!r}: file {path} not found")
    # one module per file (by its resolved path), so two files named planner.py do not shadow each other
    key = "simval_planner_" + hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]
    if key in sys.modules:
        return sys.modules[key]
    mspec = importlib.util.spec_from_file_location(key, path)
    module = importlib.util.module_from_spec(mspec)
    sys.modules[key] = module
    try:
        mspec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[key]
        raise ValueError(f"planner {spec!r}: importing {path} failed: {type(exc).__name__}: {exc}") from exc
    return module


def planner_class(spec: str) -> type:
    """The class named by ``spec`` (imported, checked for the protocol's methods; not instantiated). For
    ``agent:PATH`` the policy file must exist."""
    agent = _agent_path(spec)
    if agent is not None:
        from simval.planner.agent import AgentPlanner

        if not agent.is_file():
            raise ValueError(f"planner {spec!r}: policy file {agent} not found")
        return AgentPlanner
    where, name = _split(spec)
    if where.endswith(".py") or "/" in where or "\\" in where:
        module = _module_from_file(Path(where), spec)
    else:
        try:
            module = importlib.import_module(where)
        except ImportError as exc:
            raise ValueError(f"planner {spec!r}: cannot import module {where!r} ({exc})") from None
    cls = getattr(module, name, None)
    if cls is None:
        raise ValueError(f"planner {spec!r}: {where} has no {name!r}")
    missing = [m for m in ("reset", "plan") if not callable(getattr(cls, m, None))]
    if missing:
        raise ValueError(f"planner {spec!r}: {name} lacks {' and '.join(missing)}() of the planner protocol")
    return cls


def load_planner(spec: str = DEFAULT_PLANNER) -> Planner:
    """A new planner built from ``spec`` with no arguments (``agent:PATH``: the policy at PATH)."""
    agent = _agent_path(spec)
    if agent is not None:
        from simval.planner.agent import AgentPlanner

        return AgentPlanner(agent)
    cls = planner_class(spec)
    try:
        return cls()
    except TypeError as exc:
        raise ValueError(f"planner {spec!r}: cannot build {cls.__name__}() with no arguments ({exc})") from None
