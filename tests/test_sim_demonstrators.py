"""Sphere demonstrators: robot hidden, two spheres for sphere-hard, objects move only with a sphere."""

import mujoco
import numpy as np
import pytest

from sim.assets import AGENT_NAMES, robot_geom_ids
from sim.demonstrators import CONTACTS, SphereScripter, pair_steps, single_steps
from sim.env import FrankaKitchenEnv
from sim.render import KitchenRenderer
from sim.tasks import TASKS, is_complete


@pytest.fixture(scope="module")
def scene():
    env = FrankaKitchenEnv()
    env.reset(seed=0)
    return env, KitchenRenderer(env.model, 96, 96), mujoco.MjData(env.model)


def _segment(scene, qpos, agents, show_robot):
    env, renderer, d = scene
    d.qpos[:] = qpos
    d.mocap_pos[:] = agents
    mujoco.mj_forward(env.model, d)
    seg = renderer.render(d, show_robot=show_robot, show_agents=not show_robot, segmentation=True)
    geoms = seg[..., 0][seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)]
    return set(np.unique(geoms).tolist())


def test_robot_mode_shows_robot_and_sphere_modes_hide_it(scene):
    env, _, _ = scene
    robot = set(robot_geom_ids(env.model).tolist())
    agents = np.stack([env.data.site("end_effector").xpos, [0.0, -3.0, 0.2]])
    assert _segment(scene, env.data.qpos, agents, show_robot=True) & robot
    visible = _segment(scene, env.data.qpos, agents, show_robot=False)
    assert not visible & robot
    assert env.model.geom(f"{AGENT_NAMES[0]}_geom").id in visible


def test_sphere_hard_shows_two_spheres_and_no_robot(scene):
    env, _, _ = scene
    demo = SphereScripter(env.model, np.random.default_rng(1)).demonstrate(
        pair_steps(["kettle", "light switch"]), env.data.qpos.copy()
    )
    mid = len(demo) // 2
    visible = _segment(scene, demo.qpos[mid], demo.agents[mid], show_robot=False)
    ids = {env.model.geom(f"{n}_geom").id for n in AGENT_NAMES}
    assert ids <= visible
    assert not visible & set(robot_geom_ids(env.model).tolist())


@pytest.mark.parametrize(
    "steps",
    [
        single_steps(["microwave", "kettle", "light switch", "slide cabinet"]),
        pair_steps(["kettle", "bottom burner", "top burner", "hinge cabinet"]),
    ],
)
def test_objects_move_only_with_a_sphere_and_end_complete(scene, steps):
    env, _, d = scene
    demo = SphereScripter(env.model, np.random.default_rng(7)).demonstrate(steps, env.data.qpos.copy())
    tasks = [t for s in steps for t in s]
    assert all(is_complete(demo.qpos[-1], t) for t in tasks)
    q = np.asarray(demo.qpos)
    agents = np.asarray(demo.agents)
    for task in tasks:
        idx = list(TASKS[task].indices)
        moving = np.flatnonzero(np.abs(np.diff(q[:, idx], axis=0)).max(axis=1) > 1e-9) + 1
        assert len(moving) > 0
        site = "kettle_site" if task == "kettle" else CONTACTS[task].site
        for f in moving:
            d.qpos[:] = q[f]
            mujoco.mj_kinematics(env.model, d)
            gap = np.linalg.norm(agents[f] - d.site(site).xpos, axis=1).min()
            assert gap < 0.1, f"{task} moved at frame {f} with no sphere near it ({gap:.3f} m)"
