"""Policy inference: DDPM (60 denoising steps) vs DDIM with fewer steps, same model, same process.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_policy.py --policy RUN --encoder ENC --data DIR \\
        --demonstrator robot --rollouts 5 --out runs/bench_policy.json

For every sampler: milliseconds per action chunk (one observation, batch 1), the mean
absolute difference of its chunks from DDPM-60's on the same observations (in units of
each action dimension's range), and Task Recall of ``--rollouts`` rollouts prompted with
eval videos of ``--demonstrator``. Ratios are against DDPM-60 measured here.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

import sim  # noqa: E402, F401
from sim.dataset import KitchenDataset  # noqa: E402
from training.encoder.embed import load_embeddings  # noqa: E402
from training.evaluation.metrics import task_recall  # noqa: E402
from training.policy.data import snapshot_indices  # noqa: E402
from training.policy.runner import PolicyRunner  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True)
    ap.add_argument("--encoder", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--demonstrator", default="robot")
    ap.add_argument("--steps", default="60,20,10,4", help="Sampler step counts (60 = DDPM).")
    ap.add_argument("--chunks", type=int, default=50, help="Observations timed per sampler.")
    ap.add_argument("--rollouts", type=int, default=0, help="Rollouts per sampler (0: none).")
    ap.add_argument("--max-steps", type=int, default=400)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    runner = PolicyRunner.load(args.policy)
    model, cfg = runner.model, runner.cfg
    ds = KitchenDataset(args.data)
    prompts = list(ds.episodes("eval", args.demonstrator))
    emb = load_embeddings(args.encoder, args.data, "eval", args.demonstrator)
    robot = next(ds.episodes("robot"))
    states = robot["states"].astype(np.float32)
    picks = np.linspace(1, len(states) - 1, args.chunks).astype(int)
    obs = torch.from_numpy(np.stack([states[[t - 1, t]] for t in picks]))
    prompt = emb[prompts[0].path]
    snap = torch.from_numpy(prompt[snapshot_indices(len(prompt), cfg.snapshot)])[None]

    def chunks(k: int) -> tuple[torch.Tensor, float]:
        out, started = [], time.perf_counter()
        for i in range(len(obs)):
            a, _ = model.act(
                obs[i : i + 1], snap, generator=torch.Generator().manual_seed(i), inference_steps=k
            )
            out.append(a[0])
        return torch.stack(out), 1e3 * (time.perf_counter() - started) / len(obs)

    span = (model.action_norm.hi - model.action_norm.lo).clamp(min=1e-6)
    reference, ref_ms = chunks(cfg.diffusion_steps)
    rows = []
    for k in [int(s) for s in args.steps.split(",")]:
        actions, ms = chunks(k) if k != cfg.diffusion_steps else (reference, ref_ms)
        row = {
            "sampler": "ddpm" if k == cfg.diffusion_steps else "ddim",
            "steps": k,
            "ms_per_chunk": round(ms, 2),
            "speedup_vs_ddpm": round(ref_ms / ms, 2),
            "mean_abs_diff_vs_ddpm": round(float(((actions - reference).abs() / span).mean()), 4),
        }
        if args.rollouts:
            runner.cfg = runner.model.cfg = dataclasses.replace(cfg, inference_steps=k)
            recalls = []
            for i, ep in enumerate(prompts[: args.rollouts]):
                res = runner.rollout(emb[ep.path], seed=50_000 + i, max_steps=args.max_steps)
                recalls.append(task_recall(ep.tasks, res.completed_tasks))
            row["task_recall"] = round(float(np.mean(recalls)), 3)
            row["rollouts"] = len(recalls)
        rows.append(row)
        print(json.dumps(row), flush=True)
    result = {"policy": args.policy, "checkpoint_step": runner.step, "threads": args.threads, "rows": rows}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
