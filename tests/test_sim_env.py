import gymnasium as gym
import numpy as np
import pytest

import sim  # ENV_ID, MAX_EPISODE_STEPS (registration: rhyme_gym.pth, or sim with gymnasium loaded)
from sim.env import FRAME_SKIP, FrankaKitchenEnv


def test_registered_env_api():
    env = gym.make("rhyme/FrankaKitchen-v0", tasks=["microwave", "kettle"])
    obs, info = env.reset(seed=0)
    assert obs.shape == (30,) and info["completed_tasks"] == []
    assert env.action_space.shape == (9,)
    obs, reward, terminated, truncated, info = env.step(obs[:9])
    assert obs.shape == (30,) and reward == 0.0 and not terminated and not truncated
    env.close()


def test_control_step_is_40_substeps():
    env = FrankaKitchenEnv()
    env.reset(seed=0)
    t0 = env.data.time
    env.step(env.qpos[:9])
    assert env.data.time - t0 == pytest.approx(FRAME_SKIP * env.model.opt.timestep)


def test_velocities_optional():
    env = FrankaKitchenEnv(include_velocities=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (30 + env.model.nv,)


def test_reset_is_seeded_and_noisy():
    env = FrankaKitchenEnv()
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-4
    assert np.abs(a[:7] - c[:7]).max() < 0.05  # small noise


def test_rollout_is_deterministic():
    def run():
        env = FrankaKitchenEnv()
        obs, _ = env.reset(seed=11)
        rng = np.random.default_rng(0)
        for _ in range(15):
            obs, *_ = env.step(obs[:9] + rng.normal(0, 0.05, 9))
        return obs

    np.testing.assert_array_equal(run(), run())


@pytest.mark.parametrize(
    "action, message",
    [(np.zeros(8), "shape"), (np.full(9, np.nan), "NaN"), (np.zeros((9, 1)), "shape")],
)
def test_bad_actions_rejected(action, message):
    env = FrankaKitchenEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="unknown task"):
        FrankaKitchenEnv(tasks=["fridge"])
    with pytest.raises(ValueError, match="camera"):
        FrankaKitchenEnv(camera="nowhere")


def test_render_rgb():
    env = FrankaKitchenEnv(render_mode="rgb_array", width=48, height=40)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (40, 48, 3) and img.dtype == np.uint8
    assert img.std() > 10  # a real image, not a blank buffer
    env.close()


def test_a_fresh_interpreter_makes_the_env_by_module_and_id() -> None:
    """Gymnasium's "module:id" form imports ``sim`` itself: no import needed before ``gym.make``."""
    import subprocess
    import sys

    code = (
        "import gymnasium as gym; env = gym.make('sim:rhyme/FrankaKitchen-v0', tasks=['kettle']);"
        "obs, _ = env.reset(seed=0); print(obs.shape, env.spec.max_episode_steps)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.split() == ["(30,)", str(sim.MAX_EPISODE_STEPS)]


def test_a_fresh_interpreter_makes_the_env_by_id_alone() -> None:
    """The installed ``rhyme_gym.pth`` registers the kitchen when Gymnasium loads, and loads
    nothing heavy before: neither ``sim`` nor MuJoCo is imported until ``gym.make``."""
    import subprocess
    import sys

    code = (
        "import sys; import gymnasium as gym; print('sim' in sys.modules, 'mujoco' in sys.modules);"
        "env = gym.make('rhyme/FrankaKitchen-v0', tasks=['kettle']);"
        "obs, _ = env.reset(seed=0); print(obs.shape, env.spec.max_episode_steps)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True, cwd="/"
    )
    assert out.stdout.split() == ["False", "False", "(30,)", str(sim.MAX_EPISODE_STEPS)]


def test_the_registration_hook_is_one_shot_and_idempotent() -> None:
    import sys

    import rhyme_gym

    rhyme_gym.install()  # gymnasium is loaded here: registers at once, installs no finder
    rhyme_gym.install()
    rhyme_gym.register_env()
    import gymnasium

    assert rhyme_gym.ENV_ID in gymnasium.registry and sim.ENV_ID == rhyme_gym.ENV_ID
    assert not any(type(f).__name__ == "_RegisterAfterGymnasium" for f in sys.meta_path)


def test_the_domain_constants_are_the_model_and_the_env() -> None:
    from sim.assets import build_model
    from sim.constants import ACTION_DIM, CONTROL_HZ, FRAME_SKIP, OBS_DIM, PHYSICS_TIMESTEP

    assert build_model().opt.timestep == PHYSICS_TIMESTEP and CONTROL_HZ == 12.5
    env = FrankaKitchenEnv()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (OBS_DIM,) and env.action_space.shape == (ACTION_DIM,)
    assert env.metadata["render_fps"] == CONTROL_HZ and FRAME_SKIP == 40
    env.close()


def test_envs_of_one_process_share_one_compiled_kitchen_and_keep_their_own_state():
    """The model is compiled once per process (a rollout or a service session pays no
    compilation); stepping one env leaves another's state where it was."""
    from sim.assets import shared_model

    a, b = FrankaKitchenEnv(), FrankaKitchenEnv()
    assert a.model is b.model is shared_model()
    obs_a, _ = a.reset(seed=0)
    obs_b, _ = b.reset(seed=0)
    np.testing.assert_array_equal(obs_a, obs_b)
    for _ in range(10):
        a.step(obs_a[:9] + 0.2)
    np.testing.assert_array_equal(b.observation(), obs_b)  # b did not move
    assert not np.allclose(a.observation()[:9], obs_b[:9])
    again, _ = FrankaKitchenEnv().reset(seed=0)
    np.testing.assert_array_equal(again, obs_a)  # a fresh env on the shared model starts alike
