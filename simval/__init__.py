"""simval: MuJoCo simulation-in-the-loop validation of the perception stack."""

from perception import runtime as _runtime  # noqa: F401  (environment defaults before mujoco/torch are imported)

__version__ = "0.1.0"
