import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flymimic.drone.eval.gym_env  # noqa: F401 - registers the environment


# physical units (m/s, rad/s) are the contract, so the checker's advice to normalise is ignored
@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space")
def test_registered_env_passes_gymnasium_checker():
    env = gymnasium.make("flymimic/FlyToTarget-v0", env="urban_patio")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_observation_action_and_info_follow_the_contract():
    env = gymnasium.make("flymimic/FlyToTarget-v0", env="training_woods", render_mode="rgb_array")
    obs, info = env.reset(seed=3)
    assert obs.shape == (144, 256, 3) and obs.dtype == np.uint8
    assert env.action_space.shape == (4,) and env.action_space.dtype == np.float32
    assert info["target_in_view"] and 9 < info["distance"] < 11 and not info["success"]
    obs2, _, terminated, truncated, info = env.step(np.array([1.0, 0, 0, 0], np.float32))
    assert info["distance"] < 10.5 and info["dt"] > 0
    assert env.render().shape == (144, 256, 3)
    env.close()


def test_turning_away_terminates_with_loss_of_target():
    env = gymnasium.make("flymimic/FlyToTarget-v0", env="urban_lawn")
    env.reset(seed=0)
    for _ in range(100):
        _, reward, terminated, _, info = env.step(np.array([0, 0, 0, 1.2], np.float32))
        if terminated:
            break
    assert terminated and info["outcome"] == "lost_target" and reward < 0
    env.close()


def test_gymnasium_makes_the_env_by_module_path_in_a_fresh_interpreter():
    """Gymnasium 1.x loads no plugins; ``module:id`` imports the module that registers the id."""
    import subprocess
    import sys

    code = (
        "import gymnasium, sys; assert 'flymimic.drone' not in sys.modules; "
        "env = gymnasium.make('flymimic.drone.eval.gym_env:flymimic/FlyToTarget-v0', "
        "env='urban_patio'); obs, _ = env.reset(seed=0); print(obs.shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(144, 256, 3)"
