"""Small scenarios for the world tests, built in code (the parser is tested separately)."""

from __future__ import annotations

import pytest

from simval.world import World, load_scenario, parse_scenario


def _scenario(agents: list[dict], robot: dict | None = None, map_name: str = "campus", **top):
    doc = {"map": map_name, "duration": 20.0, "seed": 0, **top, "agents": agents}
    doc["robot"] = robot or {"start": [-14.0, -12.0, 0.0], "goal": [14.0, 8.0]}
    return parse_scenario(doc, source="test scenario")


@pytest.fixture(scope="session")
def scenario():
    """``scenario(agents, robot=None, map_name="campus", **top)``: a Scenario from plain tables."""
    return _scenario


@pytest.fixture(scope="module")
def default_world() -> World:
    """The default scenario, 3 s in (walkers mid-stride, vehicles moving)."""
    world = World(load_scenario("default"))
    world.step(3.0)
    return world
