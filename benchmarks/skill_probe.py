"""Does the skill alignment transformer pick the prompt's first task? (no rollouts needed)

For every eval prompt of ``--demonstrator``, the policy's SAT reads the standard start
observation and the prompt's snapshot and predicts a skill ``z_hat``; the nearest first-step
skill target ``z_0`` (under the policy's own rule: with a lookahead, a frame a few steps into
the first task) among the robot training episodes names the task that episode starts with. A
hit is that task being the prompt's first task. Every robot episode starts from the same
state, so ``z_0`` separates them by their first task alone (1-NN agreement among the training
episodes is printed as ``z0_separability``).

    python benchmarks/skill_probe.py --run runs/reproduce-small --data data/small [--demonstrator robot] \\
        --out runs/skill-probe-easy.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from prompt_reading import asked_tasks

from rhyme_data.dataset import KitchenDataset
from training.encoder.embed import load_embeddings
from training.encoder.identity import check_trained_on
from training.policy.data import episode_skill_targets, skill_rule
from training.policy.runner import PolicyRunner


def probe(policy: Path, encoder: Path, data: Path, demonstrator: str) -> dict:
    ds = KitchenDataset(data)
    robot = load_embeddings(encoder, data, "robot")
    episodes = [ep for ep in ds.episodes("robot") if ep.path in robot]
    first = [ep.tasks[0] for ep in episodes]
    runner = PolicyRunner.load(policy)
    check_trained_on(runner.meta, encoder, policy)
    # What the SAT is trained to predict at t = 0: the skill target under the policy's own rule
    # (with a lookahead, a frame into the first task, not the start frame every episode shares).
    rule = skill_rule(runner.cfg)
    z0 = np.stack([episode_skill_targets(robot[ep.path], ep.segments, *rule)[0] for ep in episodes])
    sim_z0 = z0 @ z0.T
    np.fill_diagonal(sim_z0, -np.inf)
    separability = float(
        np.mean([first[int(np.argmax(row))] == f for row, f in zip(sim_z0, first, strict=True)])
    )
    start = episodes[0]["states"][:1]
    prompts = load_embeddings(encoder, data, "eval", demonstrator)
    bank = (z0, np.array(first, dtype=object))  # the first-step targets, named by first task
    hits = [
        asked_tasks(runner, start, [0], prompts[ep.path], bank)[0] == ep.tasks[0]
        for ep in ds.episodes("eval", demonstrator)
    ]
    return {
        "first_task_hit_rate": float(np.mean(hits)),
        "prompts": len(hits),
        "z0_separability": separability,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, required=True, help="A `rhyme reproduce` output folder.")
    p.add_argument(
        "--demonstrator",
        default="own",
        help="Whose eval prompts: own (each policy's demonstrator) or a name, e.g. robot.",
    )
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    torch.set_num_threads(1)
    report: dict = {}
    for demo_dir in sorted((args.run / "policies").iterdir()):
        encoder = args.run / "encoders" / demo_dir.name
        for run in sorted(d for d in demo_dir.iterdir() if (d / "checkpoints").is_dir()):
            prompts_of = demo_dir.name if args.demonstrator == "own" else args.demonstrator
            report.setdefault(demo_dir.name, {})[run.name] = probe(run, encoder, args.data, prompts_of)
            print(demo_dir.name, run.name, report[demo_dir.name][run.name], flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
