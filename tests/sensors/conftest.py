import pytest
from sensor_scenes import SceneWorld, crowd_world_scene


@pytest.fixture
def crowd_world() -> SceneWorld:
    """Ground, a wall, and four box agents around the origin (one partly behind another, one behind the wall)."""
    return crowd_world_scene()
