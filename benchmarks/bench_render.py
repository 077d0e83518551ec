"""Rendered frames/s of the kitchen: as shipped vs the fast settings the datasets use
(with the decimated robot meshes, and with the full ones).

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_render.py --frames 60 --out runs/bench_render.json

Both configurations render the same states in the same process; the ratio is the point.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from sim.assets import build_model, build_spec, kitchen_xml_path  # noqa: E402
from sim.env import FRAME_SKIP, FrankaKitchenEnv  # noqa: E402
from sim.render import KitchenRenderer  # noqa: E402


def states(n: int) -> list[np.ndarray]:
    """A short real trajectory (the expert opening the microwave), so frames differ."""
    from sim.expert import run_expert

    ep, _ = run_expert(["microwave"], seed=0)
    obs = np.asarray(ep.observations)
    return [obs[i % len(obs)] for i in range(n)]


def fps_shipped(qs, size: int) -> float:
    """The scene exactly as the XML ships it (4096 shadow map, 8x MSAA, all scene flags)."""
    spec = mujoco.MjSpec.from_file(str(kitchen_xml_path()))
    fast = build_spec()  # only for the camera; copy its pose
    cam = fast.camera("overview")
    spec.worldbody.add_camera(name="overview", pos=cam.pos, quat=cam.quat, fovy=cam.fovy)
    model = spec.compile()
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, size, size)
    return _time(lambda q: _render_plain(renderer, model, data, q), qs)


def _render_plain(renderer, model, data, q):
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    renderer.update_scene(data, camera="overview")
    renderer.render()


def fps_fast(qs, size: int, show_robot: bool, decimate_robot: bool = True) -> float:
    model = build_model(decimate_robot)
    renderer = KitchenRenderer(model, size, size)
    data = mujoco.MjData(model)

    def one(q):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        renderer.render(data, show_robot=show_robot, show_agents=not show_robot)

    return _time(one, qs)


def _time(fn, qs) -> float:
    fn(qs[0])  # warm-up (context, textures)
    t = time.perf_counter()
    for q in qs:
        fn(q)
    return len(qs) / (time.perf_counter() - t)


def physics_steps_per_second(steps: int = 300) -> float:
    env = FrankaKitchenEnv()
    obs, _ = env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(steps):
        env.step(obs[:9])
    return steps / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_render.json"))
    args = ap.parse_args()
    qs = states(args.frames)
    rows = []
    for size in args.sizes:
        shipped = fps_shipped(qs, size)
        robot = fps_fast(qs, size, show_robot=True)
        full_mesh = fps_fast(qs, size, show_robot=True, decimate_robot=False)
        sphere = fps_fast(qs, size, show_robot=False)
        rows.append(
            {
                "size": size,
                "shipped_fps": shipped,
                "fast_robot_fps": robot,
                "fast_robot_full_mesh_fps": full_mesh,
                "fast_sphere_fps": sphere,
                "speedup_robot": robot / shipped,
            }
        )
        print(
            f"{size:4d}px  shipped {shipped:6.1f} fps | fast, robot {robot:6.1f} fps "
            f"({robot / shipped:4.1f}x; full robot meshes {full_mesh:5.1f}) | fast, spheres {sphere:6.1f} fps",
            flush=True,
        )
    ctrl = physics_steps_per_second()
    print(f"physics: {ctrl:.0f} control steps/s ({ctrl * FRAME_SKIP:.0f} mj_step/s)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"render": rows, "control_steps_per_s": ctrl}, indent=2))


if __name__ == "__main__":
    main()
