"""Policy training step cost: each head, with the skill transformer (SAT) on every row or on a share.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_policy_step.py --data data/small \\
        --encoder runs/enc-easy --steps 40 --out runs/bench/policy-step.json

One process, one torch thread, the same robot windows for every variant (xskill prompts:
the robot's own videos). For each variant it times ``steps`` optimiser steps after 5 warm-up
steps (median seconds per step) and, separately, the SAT's own forward + backward on the
rows it trains on (``sat_s_per_step``). Ratios are against ``small`` as it was before the
chunk head (diffusion head, batch 64, SAT on every row), measured in the same process.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from training.encoder.embed import load_embeddings
from training.policy.config import preset
from training.policy.data import PolicyData, load_robot_episodes, sample_batch
from training.policy.trainer import PolicyTrainer

VARIANTS = {
    # name: overrides of the small preset
    "diffusion, batch 64, SAT on all rows (small before)": dict(
        head="diffusion", batch_size=64, sat_batch_size=0, predicted_skill_share=0.0, skill_noise=0.0
    ),
    "diffusion, batch 256, SAT on all rows": dict(head="diffusion", sat_batch_size=0),
    "diffusion, batch 256, SAT on 64 rows": dict(
        head="diffusion", sat_batch_size=64, predicted_skill_share=0.25
    ),
    "diffusion, batch 256, SAT on 32 rows": dict(head="diffusion"),
    "chunk, batch 256, SAT on all rows": dict(sat_batch_size=0),
    "chunk, batch 256, SAT on 64 rows (small until 2026-12-17)": dict(
        sat_batch_size=64, predicted_skill_share=0.25
    ),
    "chunk, batch 256, SAT on 32 rows (small now)": dict(),
}


def time_variant(data: PolicyData, overrides: dict, steps: int) -> dict:
    cfg = preset("small", mode="xskill", threads=1, **overrides)
    trainer = PolicyTrainer(cfg, data)
    for _ in range(5):
        trainer.train_step()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        trainer.train_step()
        times.append(time.perf_counter() - t0)
    # The SAT alone on the same number of rows: forward + backward.
    model = trainer.model
    rng = np.random.default_rng(0)
    sat_times = []
    for _ in range(10):
        batch = sample_batch(
            data, cfg.batch_size, cfg.obs_horizon, cfg.pred_horizon, cfg.snapshot, rng, cfg.sat_rows
        )
        t0 = time.perf_counter()
        feats = model.features(batch["obs"][: cfg.sat_rows])
        z = model.sat(feats, batch["snapshot"])
        ((z - batch["skill"][: cfg.sat_rows]) ** 2).sum(-1).mean().backward()
        sat_times.append(time.perf_counter() - t0)
        model.zero_grad(set_to_none=True)
    step = statistics.median(times)
    return {
        "head": cfg.head,
        "batch_size": cfg.batch_size,
        "sat_rows": cfg.sat_rows,
        "s_per_step": round(step, 4),
        "sat_s_per_step": round(statistics.median(sat_times), 4),
        "rows_per_s": round(cfg.batch_size / step, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--encoder", required=True)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    robot = load_embeddings(args.encoder, args.data, "robot")
    names, states, actions, skills = load_robot_episodes(args.data, robot)
    data = PolicyData(names, states, actions, skills, {"robot": skills})
    rows = {}
    for name, overrides in VARIANTS.items():
        rows[name] = time_variant(data, overrides, args.steps)
        print(name, json.dumps(rows[name]), flush=True)
    base = next(iter(rows.values()))["s_per_step"]
    for r in rows.values():
        r["step_vs_before"] = round(r["s_per_step"] / base, 2)
    doc = {"command": "benchmarks/bench_policy_step.py", "steps": args.steps, "threads": 1, "variants": rows}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
