"""The shared contract: object classes, the box convention, and the Frame / output types.

``simval`` imports these (and other public perception modules); ``perception`` never imports ``simval``.
"""

from perception.core.classes import CLASS_NAMES, NUM_CLASSES, ObjectClass, class_from_name
from perception.core.types import Detections, Frame, Predictions, Tracks

__all__ = [
    "CLASS_NAMES",
    "NUM_CLASSES",
    "ObjectClass",
    "class_from_name",
    "Detections",
    "Frame",
    "Predictions",
    "Tracks",
]
