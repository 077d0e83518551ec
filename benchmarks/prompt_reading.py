"""Does a policy read a demonstrator's real video as well as the prompts it trained on? (no rollouts)

At every task start ``s`` of every robot training episode, the policy's skill alignment
transformer (SAT) reads the observation history ending at ``s`` and one prompt's snapshot
(evenly spaced frames, as at test time) and predicts a skill ``z_hat``. The nearest entry of a
bank of the robot episodes' own skill targets (every 4th step, each labelled with the task the
robot is doing at that step) names the task the SAT asks for; a *decision* is a hit when that is
the task the episode does next. Prompt sources, per episode:

* ``robot``: the episode's own video (what every mode trains on);
* ``imagined``: the policy's own Imagine-Demo prompts (``RUN/prompts/imagined-*.npz``; rhyme modes);
* ``paired``: the demonstrator's true video of the same episode, i.e. what a user shows.

Each source gets ``decision_hit`` (every task start) and ``first_decision_hit`` (the episode's
first task, decided at the start state). The episodes are the policy's training episodes, so
the figures measure reading, not new compositions; ``eval`` adds the held-out prompts' first
decision (``first_decision_hit`` over the demonstrator's eval videos). A RHyME policy whose
``imagined`` figures sit above its ``paired`` ones learned its imagined demos better than the
videos they stand in for: that gap is what the imagined demos fail to teach.

Each ``--variant`` also quotes its evaluation's prompt following (``rhyme policy eval --out``),
so reading and doing sit side by side:

    python benchmarks/prompt_reading.py --data data/small \\
        --variant RHyME-OT runs/reproduce-small/policies/sphere-hard/rhyme-ot \\
        runs/reproduce-small/eval/sphere-hard/rhyme-ot.json [--variant LABEL POLICY EVAL ...] \\
        --out docs/results/prompt-reading.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from _results import command_line, emit
from collect_results import dataset_labels, imagined_scores

from rhyme_data.dataset import KitchenDataset
from training.encoder.embed import load_embeddings
from training.encoder.identity import check_trained_on
from training.policy.data import episode_skill_targets, skill_rule, snapshot_indices
from training.policy.prompts import PROMPTS, paired_prompts
from training.policy.runner import PolicyRunner

BANK_STRIDE = 4
IMAGINED_FIGURES = ("segments", "task_hit_rate", "episodes_complete", "clips_used")


def step_tasks(length: int, segments: list[tuple]) -> np.ndarray:
    """The task the robot is doing at each of ``length`` steps (``""`` outside every segment)."""
    out = np.full(length, "", dtype=object)
    for task, start, end in segments:
        out[int(start) : int(end)] = task
    return out


def skill_bank(
    runner: PolicyRunner, robot: dict[str, np.ndarray], episodes: list
) -> tuple[np.ndarray, np.ndarray]:
    """``(targets [N, D], tasks [N])``: every ``BANK_STRIDE``-th skill target of ``episodes``
    under the policy's own rule (lookahead), labelled with the task being done at that step."""
    rule = skill_rule(runner.cfg)
    targets, tasks = [], []
    for ep in episodes:
        z = robot[ep.path]
        targets.append(episode_skill_targets(z, ep.segments, *rule)[::BANK_STRIDE])
        tasks.append(step_tasks(len(z), ep.segments)[::BANK_STRIDE])
    return np.concatenate(targets), np.concatenate(tasks)


@torch.no_grad()
def asked_tasks(
    runner: PolicyRunner, states: np.ndarray, steps: list[int], prompt: np.ndarray, bank: tuple
) -> list[str]:
    """The task the SAT asks for at each of ``steps`` of one episode (``states [T, obs]``)."""
    snap = prompt[snapshot_indices(len(prompt), runner.cfg.snapshot)].astype(np.float32)
    back = np.arange(1 - runner.cfg.obs_horizon, 1)  # the history ending at t, clamped at the start
    history = np.stack([states[np.maximum(t + back, 0)] for t in steps]).astype(np.float32)
    z_hat = runner.model.predict_skill(
        torch.from_numpy(history), torch.from_numpy(snap)[None].expand(len(steps), -1, -1)
    ).numpy()
    targets, tasks = bank
    return list(tasks[np.argmax(z_hat @ targets.T, axis=1)])


def read_source(
    runner: PolicyRunner,
    episodes: list,
    states: dict[str, np.ndarray],
    prompts: dict[str, np.ndarray],
    bank: tuple,
) -> dict:
    """``decision_hit`` / ``first_decision_hit`` of one prompt source over the episodes it covers
    (``states``: each episode's ``[T, obs]``)."""
    hits, firsts = [], []
    for ep in episodes:
        if ep.path not in prompts or not ep.segments:
            continue
        starts = [int(s) for _, s, _ in ep.segments]
        asked = asked_tasks(runner, states[ep.path], starts, prompts[ep.path], bank)
        ok = [a == task for a, (task, _, _) in zip(asked, ep.segments, strict=True)]
        hits += ok
        firsts.append(ok[0])
    if not firsts:
        return {"episodes": 0}
    return {
        "decision_hit": float(np.mean(hits)),
        "first_decision_hit": float(np.mean(firsts)),
        "decisions": len(hits),
        "episodes": len(firsts),
    }


def imagined_of(policy: Path) -> dict[str, np.ndarray] | None:
    """The policy's cached Imagine-Demo prompts, or None (not a rhyme mode)."""
    cached = sorted((policy / PROMPTS).glob("imagined-*.npz"))
    if not cached:
        return None
    with np.load(cached[0]) as data:
        return {k: data[k] for k in data.files}


def probe(policy: Path, data: Path | None = None) -> dict:
    """Every prompt source's decisions for one policy run (its own encoder, data, demonstrator)."""
    runner = PolicyRunner.load(policy)
    meta = runner.meta
    data = data or Path(meta["data"])
    encoder, demonstrator = meta["encoder"], meta["demonstrator"]
    check_trained_on(meta, encoder, policy)  # its encoder's folder may hold a retrained one by now
    ds = KitchenDataset(data)
    robot = load_embeddings(encoder, data, "robot", progress=False)
    episodes = [ep for ep in ds.episodes("robot") if ep.path in robot]
    bank = skill_bank(runner, robot, episodes)
    states = {ep.path: ep["states"][:] for ep in episodes}
    sources = {"robot": robot, "imagined": imagined_of(policy)}
    if any(True for _ in ds.episodes("paired", demonstrator)):
        sources["paired"] = paired_prompts(encoder, data, demonstrator)
    report = {
        "mode": runner.cfg.mode,
        "demonstrator": demonstrator,
        "imagine_segments": runner.cfg.imagine_segments,
        **{
            name: read_source(runner, episodes, states, p, bank)
            for name, p in sources.items()
            if p is not None
        },
    }
    scores = imagined_scores(policy, lambda: dataset_labels(data, demonstrator))
    if scores is not None:
        report["imagined_demos"] = {k: scores[k] for k in IMAGINED_FIGURES}
    evals = list(ds.episodes("eval", demonstrator))
    if evals:
        start = states[episodes[0].path][:1]
        prompts = load_embeddings(encoder, data, "eval", demonstrator, progress=False)
        asked = [asked_tasks(runner, start, [0], prompts[ep.path], bank)[0] for ep in evals]
        report["eval"] = {
            "first_decision_hit": float(
                np.mean([a == ep.tasks[0] for a, ep in zip(asked, evals, strict=True)])
            ),
            "episodes": len(evals),
        }
    return report


FOLLOWING = (
    "prompt_specific_recall",
    "prompt_specific_recall_stderr",
    "exact_match",
    "task_recall",
    "trials",
)


def following(evaluation: Path) -> dict:
    """What a ``rhyme policy eval`` result says of prompt following (and its null-prompt control)."""
    result = json.loads(evaluation.read_text())
    out = {k: result[k] for k in FOLLOWING}
    if result.get("null_prompt"):
        out["null_prompt_task_recall"] = result["null_prompt"]["task_recall"]
    return out


def plot(variants: dict, path: Path) -> None:
    """Reading against doing: each evaluated variant's decision hit on the real (paired) videos
    against its prompt-specific recall (± SE), one labelled point each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for label, v in variants.items():
        if "following" not in v or "paired" not in v:
            continue
        x, f = v["paired"]["decision_hit"], v["following"]
        y, err = 100 * f["prompt_specific_recall"], 100 * f["prompt_specific_recall_stderr"]
        ax.errorbar(x, y, yerr=err, fmt="o", capsize=3, label=label)
    ax.set_xlabel("decision hit at the robot's task starts, prompted by the real demonstrator video")
    ax.set_ylabel("prompt-specific recall (points)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--variant",
        nargs=3,
        action="append",
        required=True,
        metavar=("LABEL", "POLICY", "EVALUATION"),
        help="A policy run and its `rhyme policy eval` JSON (- for none); repeatable.",
    )
    p.add_argument("--data", type=Path, help="The dataset (default: each policy's own, from run.json).")
    p.add_argument("--out", type=Path)
    p.add_argument("--plot", type=Path, help="Also draw reading against prompt following (PNG).")
    args = p.parse_args()
    torch.set_num_threads(1)
    variants = {}
    for label, policy, evaluation in args.variant:
        entry = {"policy": policy, **probe(Path(policy), args.data)}
        if evaluation != "-":
            entry |= {"evaluation": evaluation, "following": following(Path(evaluation))}
        variants[label] = entry
        print(label, json.dumps({k: v for k, v in entry.items() if isinstance(v, dict)}), flush=True)
    emit({"variants": variants, "command": command_line("prompt_reading.py")}, args.out)
    if args.plot:
        plot(variants, args.plot)


if __name__ == "__main__":
    main()
