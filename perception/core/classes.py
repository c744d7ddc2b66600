"""Object classes, in KITTI order as in the paper's tables. The robot is a neighbour class for RTMCT only."""

from __future__ import annotations

from enum import IntEnum


class ObjectClass(IntEnum):
    PEDESTRIAN = 0
    CAR = 1
    CYCLIST = 2


NUM_CLASSES = len(ObjectClass)
CLASS_NAMES: tuple[str, ...] = ("Pedestrian", "Car", "Cyclist")
ROBOT_CLASS = NUM_CLASSES  # index of the robot when it appears as a neighbour class (RTMCT)

_ALIASES = {
    "pedestrian": ObjectClass.PEDESTRIAN,
    "ped": ObjectClass.PEDESTRIAN,
    "person": ObjectClass.PEDESTRIAN,
    "car": ObjectClass.CAR,
    "cyclist": ObjectClass.CYCLIST,
    "cyc": ObjectClass.CYCLIST,
}


def class_from_name(name: str) -> ObjectClass:
    """Class from a name (case-insensitive; KITTI names and short forms). Raises ValueError naming the value."""
    try:
        return _ALIASES[name.strip().lower()]
    except KeyError:
        raise ValueError(f"unknown class name {name!r}; expected one of {', '.join(CLASS_NAMES)}") from None
