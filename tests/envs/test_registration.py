"""``import simval`` registers the ids in either import order, stays light, and the env modules form no cycle."""

import subprocess
import sys

import pytest

IDS = "['simval/WheelchairCrowd-v0', 'simval/WheelchairStreet-v0', 'simval/WheelchairPlaza-v0', " + (
    "'simval/WheelchairCrowdSensors-v0']"
)


def _python(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


ORDERS = [
    "import simval; import gymnasium",
    "import gymnasium; import simval",
    "import simval; from gymnasium import spaces",
]


@pytest.mark.parametrize("imports", ORDERS)
def test_import_simval_registers_the_ids_in_either_order(imports):
    out = _python(f"{imports}\nimport gymnasium\nprint([i for i in gymnasium.registry if i.startswith('simval/')])")
    assert out == IDS


def test_the_module_form_of_the_id_needs_no_import_of_simval():
    out = _python(
        "import sys, gymnasium\n"
        "spec = gymnasium.envs.registration._find_spec('simval.envs:simval/WheelchairPlaza-v0')\n"
        "print(spec.id, spec.max_episode_steps, 'simval' in sys.modules)"
    )
    assert out == "simval/WheelchairPlaza-v0 400 True"


def test_import_simval_and_the_command_line_load_no_heavy_module():
    out = _python(
        "import sys\n"
        "from simval.cli import build_parser\n"
        "build_parser().format_help()\n"
        "print(sorted(m for m in ('torch', 'mujoco', 'gymnasium', 'simval.envs.wheelchair') if m in sys.modules))"
    )
    assert out == "[]"
    done = subprocess.run([sys.executable, "-m", "simval", "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.startswith("usage: simval")


def test_observation_types_do_not_import_the_environment():
    out = _python(
        "import sys\n"
        "import simval.envs.observations, simval.envs.render, simval.envs.state\n"
        "print('simval.envs.wheelchair' in sys.modules)"
    )
    assert out == "False"
