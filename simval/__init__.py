"""simval: MuJoCo simulation-in-the-loop validation of the perception stack."""

from perception import runtime as _runtime  # noqa: F401  (environment defaults before mujoco/torch are imported)
from simval.envs.registration import register_on_import as _register_on_import

__version__ = "0.1.0"

# gymnasium ids: gymnasium.make("simval/WheelchairCrowd-v0") works after `import simval` (gymnasium loads lazily)
_register_on_import()
