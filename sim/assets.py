"""Build the Franka Kitchen MuJoCo model from the assets in the gymnasium-robotics wheel.

The XML is loaded from the installed package at run time (never copied) and edited
with ``mujoco.MjSpec``:

* an ``overview`` camera (and a ``side`` camera) that see every task object;
* two mocap sphere "agents" for the demonstrator embodiments (visual only);
* the robot's visual geoms moved to their own geom group, so a render can show the
  robot or hide it without changing the model or the state layout;
* fast offscreen settings (no shadow map, no MSAA): ~20x faster on Mesa llvmpipe;
* the Franka's visual meshes decimated (134k to ~20k triangles, ``fast-simplification``):
  at 64 px the images are the same to within a grey level on average, and a frame with
  the robot renders ~2x faster. Physics never sees them (the robot collides through its
  own collision meshes, and the visual geoms carry no mass).
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

import sim._gl  # noqa: F401  (MUJOCO_GL before the first import of mujoco)

# isort: split
import mujoco
import numpy as np

# Geom groups used by the renderer (MjvOption.geomgroup has 6 slots).
GROUP_ROBOT = 2  # the Franka's visual meshes and its pedestal
GROUP_AGENT = 5  # the demonstrator spheres
AGENT_NAMES = ("agent0", "agent1")
AGENT_RADIUS = 0.04
AGENT_RGBA = ((0.95, 0.45, 0.1, 1.0), (0.15, 0.55, 0.95, 1.0))
HIDDEN_AGENT_POS = np.array([0.0, -3.0, 0.2])  # parked out of every camera's view

# Cameras: name -> (position, point looked at). The overview sees all 7 task objects.
CAMERAS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "overview": ((-0.3, -1.1, 3.0), (-0.35, 0.5, 2.05)),
    "side": ((-0.9, -0.6, 2.9), (-0.35, 0.5, 2.05)),
}
DEFAULT_CAMERA = "overview"
# Share of the triangles each robot visual mesh of at least MIN_DECIMATED_FACES keeps.
ROBOT_MESH_KEEP = 0.1
MIN_DECIMATED_FACES = 2000


def kitchen_xml_path() -> Path:
    """Path of ``kitchen_env_model.xml`` inside the installed gymnasium-robotics package.

    Located with ``find_spec`` so the package (which registers dozens of envs and
    prints warnings on import) is never imported.
    """
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("gymnasium-robotics is not installed; it ships the Franka Kitchen assets")
    root = Path(next(iter(spec.submodule_search_locations)))
    path = root / "envs" / "assets" / "kitchen_franka" / "kitchen_assets" / "kitchen_env_model.xml"
    if not path.is_file():
        raise RuntimeError(f"Franka Kitchen assets not found at {path}")
    return path


def _look_at_quat(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a MuJoCo camera at ``pos`` looking at ``target`` (world z up)."""
    forward = target - pos
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    # MuJoCo cameras look along -z with +y up: columns of the rotation are x=right, y=up, z=-forward.
    rot = np.stack([right, up, -forward], axis=1)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.flatten())
    return quat


def _robot_body_names(spec: mujoco.MjSpec) -> set[str]:
    """Names of the Franka's bodies: the pedestal (first body under the world) and its subtree."""
    pedestal = spec.worldbody.first_body()
    names = {pedestal.name}
    stack = [pedestal]
    while stack:
        body = stack.pop()
        child = body.first_body()
        while child is not None:
            names.add(child.name)
            stack.append(child)
            child = body.next_body(child)
    return names


@functools.lru_cache(maxsize=1)
def _decimated_robot_meshes() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Robot visual mesh name -> (vertices [V, 3] in the file's frame, faces [F, 3]), once per process.

    The compiled model holds each mesh welded and moved to its inertial frame
    (``mesh_pos``, ``mesh_quat``); the decimated vertices are moved back, so the geoms
    that use them keep their placement.
    """
    import fast_simplification

    model = _raw_spec().compile()
    names = {
        model.mesh(model.geom_dataid[g]).name
        for g in np.flatnonzero(model.geom_group == GROUP_ROBOT)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
    }
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name in sorted(names):
        i = model.mesh(name).id
        fa, fn = model.mesh_faceadr[i], model.mesh_facenum[i]
        if fn < MIN_DECIMATED_FACES:
            continue
        va, vn = model.mesh_vertadr[i], model.mesh_vertnum[i]
        verts, faces = fast_simplification.simplify(
            model.mesh_vert[va : va + vn], model.mesh_face[fa : fa + fn], target_reduction=1 - ROBOT_MESH_KEEP
        )
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.mesh_quat[i])
        out[name] = (verts @ rot.reshape(3, 3).T + model.mesh_pos[i], faces)
    return out


def _raw_spec() -> mujoco.MjSpec:
    """The kitchen XML with the robot's visual geoms in ``GROUP_ROBOT``, nothing else changed."""
    spec = mujoco.MjSpec.from_file(str(kitchen_xml_path()))
    pedestal = spec.worldbody.first_body()
    if not pedestal.name:
        pedestal.name = "robot_pedestal"
    robot_bodies = _robot_body_names(spec)
    for geom in spec.geoms:
        body = geom.parent
        if body.name in robot_bodies and geom.group == 0:
            geom.group = GROUP_ROBOT
    return spec


def build_spec(decimate_robot: bool = True) -> mujoco.MjSpec:
    """The kitchen as the project renders and simulates it (``decimate_robot=False``: the full meshes)."""
    spec = _raw_spec()
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    decimated = _decimated_robot_meshes() if decimate_robot else {}
    for mesh in spec.meshes:
        if mesh.name in decimated:
            verts, faces = decimated[mesh.name]
            mesh.file = ""  # the vertices below replace the STL (already scaled)
            mesh.scale = [1.0, 1.0, 1.0]
            mesh.uservert = verts.ravel().tolist()
            mesh.userface = faces.astype(np.int32).ravel().tolist()

    for name, (pos, target) in CAMERAS.items():
        p = np.asarray(pos, dtype=float)
        spec.worldbody.add_camera(
            name=name, pos=p, quat=_look_at_quat(p, np.asarray(target, dtype=float)), fovy=60.0
        )

    for name, rgba in zip(AGENT_NAMES, AGENT_RGBA, strict=True):
        body = spec.worldbody.add_body(name=name, mocap=True, pos=HIDDEN_AGENT_POS)
        body.add_geom(
            name=f"{name}_geom",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[AGENT_RADIUS, 0, 0],
            rgba=rgba,
            contype=0,
            conaffinity=0,
            group=GROUP_AGENT,
        )
    return spec


def build_model(decimate_robot: bool = True) -> mujoco.MjModel:
    """A fresh compiled kitchen model (compilation ~0.15-0.25 s; see ``shared_model``)."""
    return build_spec(decimate_robot).compile()


@functools.lru_cache(maxsize=2)
def shared_model(decimate_robot: bool = True) -> mujoco.MjModel:
    """The kitchen compiled once per process, shared by every env of the process.

    MuJoCo reads an ``mjModel`` and writes only the ``mjData`` it is given (``mj_step``,
    ``mj_forward``; one model, many datas is its documented way to run in parallel), and no
    code here writes to a model, so each env keeps its own ``MjData`` over this one model: a
    rollout, a service session or an evaluation trial no longer pays the compilation (which
    was most of a served ``/act``'s first chunk). Code that must change a model takes
    ``build_model()``'s own copy instead.
    """
    return build_model(decimate_robot)


def robot_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of every geom (visual or collision) attached to a robot body."""
    # Robot collision meshes sit in group 3 (the world's are in 4), the visual ones in GROUP_ROBOT.
    return np.flatnonzero(np.isin(model.geom_group, [GROUP_ROBOT, 3]))
