"""Is our XSkill robust to demonstrator prompts because of its policy's regularisers?

The ``small`` policy preset trains the head on noisy skills (``skill_noise`` 0.3) and on a
share of the skill transformer's own predictions (``predicted_skill_share`` 0.125): both make
the head tolerate a skill that is off, which may be what keeps an unseen demonstrator's
prompt from failing. The paper's XSkill has neither. This trains the ``xskill`` policy of a
reproduction again with both off (same encoder view: the raw embeddings; same data, seed and
steps), evaluates it like the run's cells (prompt-specific recall, exact match, the
null-prompt control) and writes both side by side::

    python benchmarks/xskill_robustness.py --run runs/reproduce-small --demonstrator sphere-easy \\
        --demonstrator sphere-hard --out docs/results/xskill-robustness.json

Policies and evaluations go under ``RUN/ablations/xskill-no-regularisers/<demo>/`` and are
reused by a rerun. The run's own cell is read from ``RUN/eval/<demo>/xskill.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from _results import command_line

from training.evaluation.summary import pool_seeds
from training.manifest import Manifest

ABLATION = "xskill-no-regularisers"
OFF = {"skill_noise": 0.0, "predicted_skill_share": 0.0}
FIGURES = ("prompt_specific_recall", "exact_match", "task_recall", "task_imprecision")


def cell_summary(evaluation: dict) -> dict:
    """A cell's figures with their standard errors over trials, and its null-prompt control."""
    cell = pool_seeds({0: evaluation})
    out = {k: cell[k] for k in FIGURES}
    out |= {f"{k}_stderr": cell.get(f"{k}_stderr") for k in FIGURES if cell.get(f"{k}_stderr") is not None}
    null = cell.get("null_prompt")
    out["null_prompt"] = (
        None if null is None else {k: null[k] for k in ("task_recall", "tasks_per_trial", "trials")}
    )
    out["trials"] = cell["trials"]
    return out


def train_ablation(run: str, demo: str) -> str:
    """Train ``demo``'s ablated policy (resumed or skipped when done); returns its run folder.
    Runs in a worker process: the two demonstrators' policies train side by side, one torch
    thread each, as ``rhyme reproduce`` trains its cells."""
    from training.policy.config import preset
    from training.policy.trainer import train
    from training.reproduce import ReproduceConfig, _finished

    run_dir = Path(run)
    cfg = ReproduceConfig.load(run_dir / "reproduce.json")
    manifest = Manifest.load(run_dir / "manifest.json")
    out = run_dir / "ablations" / ABLATION / demo / "policy"
    pol_cfg = preset(cfg.policy_preset, mode="xskill", steps=cfg.policy_steps, seed=0, **OFF)
    if not _finished(out, pol_cfg.steps, pol_cfg.max_minutes):
        train(pol_cfg, manifest.data, manifest.encoder(demo, "xskill"), demo, out, progress=False)
    return str(out)


def evaluate_ablation(run: Path, demo: str, workers: int) -> dict:
    """The ablated policy's evaluation, as the run evaluates its cells (cached)."""
    from training.evaluation.evaluate import evaluate_policy, write_result
    from training.reproduce import ReproduceConfig

    cfg = ReproduceConfig.load(run / "reproduce.json")
    manifest = Manifest.load(run / "manifest.json")
    folder = run / "ablations" / ABLATION / demo
    path = folder / "eval.json"
    if not path.is_file():
        result = evaluate_policy(
            folder / "policy",
            manifest.encoder(demo, "xskill"),
            manifest.data,
            demo,
            checkpoints=cfg.eval_checkpoints,
            max_steps=cfg.eval_max_steps,
            max_prompts=cfg.eval_prompts,
            workers=workers,
        )
        write_result(result, path)
    return json.loads(path.read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, required=True, help="A `rhyme reproduce` output folder.")
    p.add_argument("--demonstrator", action="append", required=True)
    p.add_argument("--workers", type=int, default=2, help="Rollout processes.")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    report: dict = {
        "command": command_line("xskill_robustness.py"),
        "run": str(args.run),
        "ablation": OFF,
        "demonstrators": {},
    }
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(len(args.demonstrator), mp.get_context("spawn")) as pool:
        policies = dict(
            zip(
                args.demonstrator,
                pool.map(train_ablation, [str(args.run)] * len(args.demonstrator), args.demonstrator),
                strict=True,
            )
        )
    for demo in args.demonstrator:
        baseline = json.loads((args.run / "eval" / demo / "xskill.json").read_text())
        report["demonstrators"][demo] = {
            "xskill": cell_summary(baseline),
            ABLATION: cell_summary(evaluate_ablation(args.run, demo, args.workers)),
            "policy": policies[demo],
        }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
