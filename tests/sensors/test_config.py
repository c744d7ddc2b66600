import tomllib

import pytest

from simval.sensors.camera import NIGHT
from simval.sensors.config import rig_config_from_table
from simval.sensors.lidar import OS1_128, RS16, VLP16

EXAMPLE = """
[sensors]
seed = 7
noise = true

[sensors.lidar]
model = "vlp16"
max_range = 80.0
slices = 20
deskew = true
range_sigma = 0.03

[sensors.camera]
lighting = "night"
read_sigma = 2.5
calibration_rotation_deg = [0.0, 1.0, 0.0]
"""


def test_example_table_fills_the_config():
    cfg = rig_config_from_table(tomllib.loads(EXAMPLE)["sensors"], "x.toml")
    assert cfg.seed == 7 and cfg.lidar.pattern is VLP16 and cfg.lidar.max_range == 80.0
    assert cfg.lidar.slices == 20 and cfg.lidar.deskew and cfg.lidar.noise.range_sigma == 0.03
    assert cfg.lidar.noise.angle_sigma_deg == 0.01  # default kept
    assert cfg.camera.lighting is NIGHT and cfg.camera.noise.read_sigma == 2.5
    assert cfg.camera.calibration_error.rotation_deg == (0.0, 1.0, 0.0)
    default = rig_config_from_table({})
    assert default.lidar.pattern is RS16 and default.camera is not None and default.visibility
    os1 = rig_config_from_table({"lidar": {"model": "os1_128"}, "camera": {"enabled": False}})
    assert os1.lidar.pattern is OS1_128 and os1.lidar.num_azimuths == 1024 and os1.camera is None


@pytest.mark.parametrize(
    "table, message",
    [
        ({"lidar": {"model": "hdl64"}}, r"x.toml: sensors.lidar.model: 'hdl64' is not one of os1_128, rs16, vlp16"),
        ({"lidar": {"max_rnage": 5.0}}, r"sensors.lidar.max_rnage: unknown key"),
        ({"lidar": {"max_range": "far"}}, r"sensors.lidar.max_range: expected a finite number, got 'far'"),
        ({"lidar": {"azimuth_step_deg": 0.1}}, r"sensors.lidar.model: LidarConfig: azimuth_step_deg=0.1"),
        ({"lidar": {"drop_rate": 1.5}}, r"sensors.lidar.range_sigma: LidarNoise.drop_rate must lie in \[0, 1\)"),
        ({"lidar": {"slices": 2.5}}, r"sensors.lidar.slices: expected an integer, got 2.5"),
        ({"camera": {"lighting": "dusk"}}, r"sensors.camera.lighting: 'dusk' is not one of day, night, overcast"),
        ({"camera": {"exposure": 0.0}}, r"sensors.camera.exposure: ImageNoise.exposure must be > 0"),
        ({"camera": {"calibration_translation_m": [1, 2]}}, r"calibration_translation_m: expected 3 finite numbers"),
        ({"lidar": 3}, r"sensors.lidar: expected a table, got 3"),
        ({"noise": "yes"}, r"sensors.noise: expected true or false, got 'yes'"),
        ({"seed": -1}, r"x.toml: sensors.seed: must be >= 0, got -1"),
        ({"seed": 1.5}, r"x.toml: sensors.seed: expected an integer, got 1.5"),
    ],
)
def test_bad_tables_name_file_field_and_value(table, message):
    with pytest.raises(ValueError, match=message):
        rig_config_from_table(table, "x.toml")


def test_scenario_file_carries_its_sensors_table():
    from simval.world import parse_scenario

    doc = tomllib.loads('map = "campus"\n' + EXAMPLE)
    sc = parse_scenario(doc, source="s.toml")
    assert sc.sensors.lidar.pattern is VLP16 and sc.sensors.seed == 7
    assert parse_scenario({"map": "campus"}).sensors is None
    with pytest.raises(ValueError, match=r"s.toml: sensors.lidar.model: 'x' is not one of"):
        parse_scenario({"map": "campus", "sensors": {"lidar": {"model": "x"}}}, source="s.toml")
    with pytest.raises(ValueError, match=r"s.toml: sensors.seed: must be >= 0, got -1"):
        parse_scenario({"map": "campus", "sensors": {"seed": -1}}, source="s.toml")
