"""perception: UniMT detection, SimpleTrack tracking and RTMCT prediction on any Frame, simulated or real."""

from perception import runtime as _runtime  # noqa: F401  (environment defaults before torch is imported)
