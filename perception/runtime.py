"""Process-wide environment defaults, applied in one place.

Imported first by both ``simval`` and ``perception`` so that the variables are set before ``mujoco`` or ``torch``
read them. A value the user already set is never overridden.

- ``MUJOCO_GL=egl``: off-screen rendering without a display (llvmpipe EGL works with no system package).
- ``OMP_WAIT_POLICY=PASSIVE``: with the default spin-wait, two torch threads on a 2-core machine run up to 10x slower
  than one (measured; see docs/performance.md). Passive waiting keeps two threads at least as fast as one.
"""

from __future__ import annotations

import os

ENV_DEFAULTS: dict[str, str] = {
    "MUJOCO_GL": "egl",
    "OMP_WAIT_POLICY": "PASSIVE",
}


def apply_env_defaults() -> None:
    for key, value in ENV_DEFAULTS.items():
        os.environ.setdefault(key, value)


apply_env_defaults()
