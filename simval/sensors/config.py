"""The ``[sensors]`` table of a scenario file mapped onto ``SensorRigConfig``. Example::

    [sensors]
    seed = 0
    noise = true              # false: ideal sensors
    visibility = true         # camera visibility truth (extra segmentation renders)

    [sensors.lidar]
    model = "rs16"            # rs16 | vlp16 | os1_128 (the beam pattern and its defaults)
    rate_hz = 10.0
    azimuth_step_deg = 0.2
    min_range = 0.4           # m
    max_range = 150.0         # m
    slices = 10               # azimuth slices per sweep (motion distortion); 1 = snapshot
    deskew = false
    range_sigma = 0.02        # m
    angle_sigma_deg = 0.01
    drop_rate = 0.0
    weak_signal = 0.01

    [sensors.camera]
    enabled = true
    lighting = "day"          # day | overcast | night
    exposure = 1.0
    read_sigma = 0.0          # 8-bit levels
    calibration_rotation_deg = [0.0, 0.0, 0.0]
    calibration_translation_m = [0.0, 0.0, 0.0]

Every key is optional; a misspelt key, a wrong type or a bad value (a negative ``seed``, for one) is a ValueError naming
the file, the field and the value.
"""

from __future__ import annotations

from dataclasses import replace

from simval.io.tables import TomlTable
from simval.sensors.camera import LIGHTING_PRESETS, CalibrationError, CameraConfig, ImageNoise
from simval.sensors.lidar import LidarConfig, LidarNoise, os1_128_config, vlp16_config
from simval.sensors.rig import SensorRigConfig

LIDAR_MODELS = {"rs16": LidarConfig, "vlp16": vlp16_config, "os1_128": os1_128_config}  # preset constructors


def rig_config_from_table(table: dict, source: str = "<scenario>") -> SensorRigConfig:
    """``SensorRigConfig`` from a scenario's ``[sensors]`` table (a dict from tomllib)."""
    t = TomlTable(source, "sensors", table)
    lt, ct = t.section("lidar"), t.section("camera")

    model = lt.choice("model", "rs16", LIDAR_MODELS)
    base = LIDAR_MODELS[model]()
    d = base.noise
    noise = lt.build(
        "range_sigma",
        LidarNoise,
        range_sigma=lt.number("range_sigma", d.range_sigma),
        angle_sigma_deg=lt.number("angle_sigma_deg", d.angle_sigma_deg),
        drop_rate=lt.number("drop_rate", d.drop_rate),
        weak_signal=lt.number("weak_signal", d.weak_signal),
    )
    lidar = lt.build(
        "model",
        replace,
        base,
        rate_hz=lt.number("rate_hz", base.rate_hz),
        azimuth_step_deg=lt.number("azimuth_step_deg", base.azimuth_step_deg),
        min_range=lt.number("min_range", base.min_range),
        max_range=lt.number("max_range", base.max_range),
        slices=lt.integer("slices", base.slices),
        deskew=lt.boolean("deskew", base.deskew),
        noise=noise,
    )
    lt.finish()

    camera = None
    if ct.boolean("enabled", True):
        cd = CameraConfig()
        lighting = LIGHTING_PRESETS[ct.choice("lighting", cd.lighting.name, LIGHTING_PRESETS)]
        image_noise = ct.build(
            "exposure", ImageNoise, exposure=ct.number("exposure", 1.0), read_sigma=ct.number("read_sigma", 0.0)
        )
        calib = CalibrationError(
            rotation_deg=ct.vector("calibration_rotation_deg", 3, (0.0, 0.0, 0.0)),
            translation_m=ct.vector("calibration_translation_m", 3, (0.0, 0.0, 0.0)),
        )
        camera = CameraConfig(lighting=lighting, noise=image_noise, calibration_error=calib)
    ct.finish()

    config = SensorRigConfig(
        lidar=lidar,
        camera=camera,
        noise=t.boolean("noise", True),
        visibility=t.boolean("visibility", True),
        seed=t.integer("seed", 0, lo=0),  # numpy seeds are non-negative
    )
    t.finish()
    return config
