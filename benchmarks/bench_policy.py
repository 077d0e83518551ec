"""Diffusion-head inference: sampler and step count against the 60-step DDPM chain, same model and process.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_policy.py --policy RUN --encoder ENC --data DIR \\
        --demonstrator robot --rollouts 5 --out runs/bench_policy.json

For every ``sampler:steps`` (``ddpm`` = ancestral over the respaced chain, ``ddim`` = eta 0):

* milliseconds per action chunk (prompt-conditioned ``act``, one observation, batch 1);
* open-loop error of the diffusion head: on robot training episodes, conditioned on the
  recorded observations and the robot's own skill embedding ``z_t`` (what the head is
  trained on), the mean absolute error in radians between the sampled 16-action chunk and
  the recorded actions over the 7 arm joints; ``hold`` is the error of repeating the
  current joint positions, a floor any useful head must beat;
* optionally Task Recall of ``--rollouts`` closed-loop rollouts prompted with eval videos.

Speed-ups are against ``ddpm:60`` measured here.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from rhyme_data.dataset import KitchenDataset  # noqa: E402
from training.encoder.embed import load_embeddings  # noqa: E402
from training.evaluation.metrics import task_recall  # noqa: E402
from training.policy.data import snapshot_indices  # noqa: E402
from training.policy.runner import Execution, PolicyRunner  # noqa: E402

ARM = slice(0, 7)


def open_loop_windows(data: str, encoder: str, episodes: int, times: tuple[int, ...]) -> list[tuple]:
    """``(obs [1, 2, 30], z [1, D], recorded actions [<=16, 9])`` at ``times`` of the first episodes."""
    robot = load_embeddings(encoder, data, "robot")
    out = []
    for ep in list(KitchenDataset(data).episodes("robot"))[:episodes]:
        s, a, z = ep["states"].astype(np.float32), ep["actions"].astype(np.float32), robot[ep.path]
        for t in times:
            if t < len(s):
                obs = s[np.clip([t - 1, t], 0, len(s) - 1)]
                out.append((torch.from_numpy(obs[None]), torch.from_numpy(z[t][None]), a[t : t + 16]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True)
    ap.add_argument("--encoder", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--demonstrator", default="robot")
    ap.add_argument("--samplers", default="ddpm:60,ddpm:20,ddpm:10,ddpm:5,ddim:60,ddim:20,ddim:10,ddim:5")
    ap.add_argument("--chunks", type=int, default=30, help="Observations timed per sampler.")
    ap.add_argument("--episodes", type=int, default=24, help="Robot episodes for the open-loop error.")
    ap.add_argument("--rollouts", type=int, default=0, help="Rollouts per sampler (0: none).")
    ap.add_argument("--max-steps", type=int, default=400)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if PolicyRunner.load(args.policy).cfg.head != "diffusion":
        raise SystemExit(
            f"{args.policy} has no diffusion head: samplers do not apply (see `rhyme policy report`)"
        )

    ds = KitchenDataset(args.data)
    prompts = list(ds.episodes("eval", args.demonstrator))
    emb = load_embeddings(args.encoder, args.data, "eval", args.demonstrator)
    windows = open_loop_windows(args.data, args.encoder, args.episodes, (0, 40, 120, 200))
    hold = float(np.mean([np.abs(o[0, -1, ARM].numpy() - a[:, ARM]).mean() for o, _, a in windows]))
    states = next(ds.episodes("robot"))["states"].astype(np.float32)
    picks = np.linspace(1, len(states) - 1, args.chunks).astype(int)
    timing_obs = torch.from_numpy(np.stack([states[[t - 1, t]] for t in picks]))
    prompt = emb[prompts[0].path]

    rows = []
    for spec in args.samplers.split(","):
        sampler, steps = spec.split(":")
        runner = PolicyRunner.load(args.policy, execution=Execution(int(steps), sampler))
        model = runner.model
        snap = torch.from_numpy(prompt[snapshot_indices(len(prompt), runner.cfg.snapshot)])[None]
        with torch.no_grad():
            started = time.perf_counter()
            for i in range(len(timing_obs)):
                model.act(timing_obs[i : i + 1], snap, generator=torch.Generator().manual_seed(i))
            ms = 1e3 * (time.perf_counter() - started) / len(timing_obs)
            errors = []
            gen = torch.Generator().manual_seed(0)
            for obs, z, recorded in windows:
                chunk = model.act_with_skill(obs, z, gen)[0, : len(recorded)].numpy()
                errors.append(np.abs(chunk[:, ARM] - recorded[:, ARM]).mean())
        row = {
            "sampler": sampler,
            "steps": int(steps),
            "ms_per_chunk": round(ms, 2),
            "open_loop_error_rad": round(float(np.mean(errors)), 4),
            "hold_error_rad": round(hold, 4),
        }
        if args.rollouts:
            recalls = []
            for i, ep in enumerate(prompts[: args.rollouts]):
                res = runner.rollout(emb[ep.path], seed=50_000 + i, max_steps=args.max_steps)
                recalls.append(task_recall(ep.tasks, res.completed_tasks))
            row["task_recall"] = round(float(np.mean(recalls)), 3)
            row["rollouts"] = len(recalls)
        rows.append(row)
        print(json.dumps(row), flush=True)
    base = next((r["ms_per_chunk"] for r in rows if (r["sampler"], r["steps"]) == ("ddpm", 60)), None)
    for r in rows:
        r["speedup_vs_ddpm60"] = round(base / r["ms_per_chunk"], 2) if base else None
    result = {
        "policy": args.policy,
        "checkpoint_step": runner.step,
        "threads": args.threads,
        "open_loop_windows": len(windows),
        "rows": rows,
    }
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
