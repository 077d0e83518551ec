"""Sphere demonstrators: robot hidden, two spheres for sphere-hard, objects move only with a sphere."""

import mujoco
import numpy as np
import pytest

from sim.assets import AGENT_NAMES, robot_geom_ids
from sim.demonstrators import CONTACTS, SphereScripter, joint_couplings, pair_steps, single_steps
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


def test_joints_the_kitchen_couples_follow_the_dragged_one(scene):
    """Turning a knob raises its burner plate and the switch moves the light, as the model's
    joint equalities make them do under the robot's physics (the plate is what shows a
    burner is on)."""
    env, _, _ = scene
    model = env.model
    steps = single_steps(["bottom burner", "top burner", "light switch"])
    q = np.asarray(
        SphereScripter(model, np.random.default_rng(3)).demonstrate(steps, env.data.qpos.copy()).qpos
    )
    couplings = joint_couplings(model)
    assert len(couplings) == 5  # four knobs and the light switch
    for e in range(model.neq):
        if model.eq_type[e] != mujoco.mjtEq.mjEQ_JOINT:
            continue
        y = q[:, model.jnt_qposadr[model.eq_obj1id[e]]]
        x = q[:, model.jnt_qposadr[model.eq_obj2id[e]]]
        lo, hi = model.jnt_range[model.eq_obj2id[e]]
        # within what the physics left at reset (~3e-7 m); a plate travels 9e-3 m
        np.testing.assert_allclose(x, np.clip(y / model.eq_data[e, 1], lo, hi), atol=1e-5)
    for task in ("bottom burner", "top burner", "light switch"):
        follower = TASKS[task].indices[1]
        # the goals of the coupled joints are negative: -0.01 m (a plate), -0.05 m (the light)
        assert q[-1, follower] <= 0.4 * TASKS[task].goal[1], f"{task}: its coupled joint did not move"


def test_a_nonlinear_joint_equality_is_refused():
    spec = mujoco.MjSpec.from_string(
        """<mujoco><worldbody><body><joint name="a" type="slide"/><geom size=".1"/>
        <body><joint name="b" type="slide"/><geom size=".1"/></body></body></worldbody>
        <equality><joint joint1="a" joint2="b" polycoef="0 1 0.5 0 0"/></equality></mujoco>"""
    )
    with pytest.raises(ValueError, match="not linear"):
        joint_couplings(spec.compile())
