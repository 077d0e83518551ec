"""What generator 4 changed in a sphere demonstrator's video: the burner plates and the light.

Scripts one sphere-medium demonstration of the knob and switch tasks (``SphereScripter``, as
``rhyme data generate`` does), renders its last frame as generator 4 does (each joint the
kitchen couples to a dragged one follows it, ``sim.demonstrators.follow``) and as generator 3
did (the coupled joints left where they started), and writes the two frames with their
difference beside them (``--out`` PNG) and the coupled joints' values and the changed pixels
(the JSON beside it).

    python benchmarks/burner_plates.py --out docs/results/burner-plates.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

TASKS = ("top burner", "bottom burner", "light switch")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/results/burner-plates.png"))
    ap.add_argument("--size", type=int, default=192, help="frame side in pixels")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import imageio.v3 as iio

    from sim.demonstrators import SphereScripter, joint_couplings, single_steps
    from sim.env import FrankaKitchenEnv
    from sim.generate import render_states

    env = FrankaKitchenEnv(init_noise=True)
    env.reset(seed=args.seed)
    start = env.data.qpos.copy()
    demo = SphereScripter(env.model, np.random.default_rng(args.seed)).demonstrate(single_steps(TASKS), start)
    now = np.asarray(demo.qpos[-1])
    before = now.copy()
    followers = sorted({c.follower for cs in joint_couplings(env.model).values() for c in cs})
    before[followers] = start[followers]  # generator 3: what a knob drives never moved
    states = np.stack([before, now]).astype(np.float32)
    agents = np.repeat(np.asarray(demo.agents[-1:], dtype=np.float32), 2, axis=0)
    old, new = render_states(states, agents, False, args.size)
    diff = np.abs(new.astype(int) - old.astype(int)).max(axis=-1) > 8
    mark = new.copy()
    mark[diff] = (255, 255, 0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(args.out, np.concatenate([old, new, mark], axis=1))
    record = {
        "tasks": list(TASKS),
        "image_size": args.size,
        "coupled_joints": {
            str(f): {"generator_3": float(before[f]), "generator_4": float(now[f])} for f in followers
        },
        "pixels_changed": int(diff.sum()),
        "figure": str(args.out),
        "command": "python benchmarks/burner_plates.py " + " ".join(sys.argv[1:]),
    }
    args.out.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    print(json.dumps({k: record[k] for k in ("coupled_joints", "pixels_changed")}))


if __name__ == "__main__":
    main()
