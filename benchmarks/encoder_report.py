"""Retrieval accuracy of one encoder per demonstrator, with figures: ``docs/results/encoder-small.json``.

For each ``--run DEMONSTRATOR=RUN``: ``rhyme encoder eval``'s figures (OT / TCC / frame-level
top-1, OT confusion, k-NN embodiment purity, prototype overlap, paired-frame match, t-SNE
and OT-cost PNGs) on the embeddings the run serves (or, with ``--whiten`` / ``--no-whiten``,
on those), the raw and the whitened embeddings' OT / TCC / centroid top-1 beside them, the
run's training summary (steps, seconds, first and last losses), the state oracle (the same
retrieval with the object joints as the embedding, ``encoder_state_probe.state_oracle``: what an
encoder that kept exactly the object state would reach) and the issue's targets.

    python benchmarks/encoder_report.py --data data/small \\
        --run sphere-easy=runs/g4/dsbn-easy --run sphere-medium=runs/g4/dsbn-medium --run sphere-hard=runs/g4/dsbn-hard \\
        --figures docs/results/encoder-small- --out docs/results/encoder-small.json
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

# OT top-1 the encoder at the reference's scale aims for; on each, OT must also beat TCC and
# the frame centroid (sequence-level matching is the paper's Q3 claim)
TARGETS = {"sphere-easy": 0.90, "sphere-medium": 0.85, "sphere-hard": 0.60}


def training_summary(run: Path) -> dict:
    from training.runs import RunDir

    rows = RunDir(run).metrics()
    config = RunDir(run).config_dict()
    if not rows:
        return {"preset": config.get("preset")}
    keys = ("loss", "swav", "tcn")
    return {
        "preset": config.get("preset"),
        "steps": rows[-1]["step"],
        "of_steps": config.get("steps"),
        "train_seconds": rows[-1]["elapsed_s"],
        "first_losses": {k: round(rows[0][k], 3) for k in keys if k in rows[0]},
        "final_losses": {k: round(rows[-1][k], 3) for k in keys if k in rows[-1]},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--run", action="append", required=True, help="DEMONSTRATOR=RUN, repeated")
    parser.add_argument("--whiten", action=argparse.BooleanOptionalAction, default=None)
    parser.add_argument("--figures", default="docs/results/encoder-small-", help="path prefix of the PNGs")
    parser.add_argument("--out", type=Path, default=Path("docs/results/encoder-small.json"))
    args = parser.parse_args()

    from encoder_state_probe import state_oracle

    from rhyme_data.dataset import KitchenDataset
    from training.encoder.evaluate import evaluate_run, worst_confusions

    card = json.loads((args.data / "card.json").read_text())
    report: dict = {
        "dataset": str(args.data),
        "generator_version": card.get("generator_version"),
        "demonstrators": {},
        "targets": {},
    }
    report["command"] = "python benchmarks/encoder_report.py " + " ".join(
        [f"--data {args.data}"]
        + (["--whiten" if args.whiten else "--no-whiten"] if args.whiten is not None else [])
        + [f"--run {r}" for r in args.run]
        + [f"--figures {args.figures}", f"--out {args.out}"]
    )
    for item in args.run:
        demo, _, run = item.partition("=")
        run_path = Path(run)
        result = evaluate_run(run_path, args.data, [demo], figures=args.figures, whiten=args.whiten)[demo]
        # Both views side by side, whichever one the figures above are of.
        for view, whiten in (("raw", False), ("with_whitening", True)):
            other = evaluate_run(run_path, args.data, [demo], whiten=whiten, diagnostics=False)[demo]
            result[view] = {m: other[m] for m in ("ot", "tcc", "frame_centroid", "frame_best")}
        worst = worst_confusions(result.get("ot_confusion", {}))
        result["ot_worst_rows"] = {task: [other, round(share, 3)] for task, (other, share) in worst.items()}
        # The ceiling of these queries: the same retrieval with the object state as the embedding.
        result["state_oracle"] = state_oracle(KitchenDataset(args.data), demo)
        result["run"] = str(run_path)
        result["train"] = training_summary(run_path)
        shutil.copyfile(run_path / "losses.png", f"{args.figures}losses-{demo}.png")
        report["demonstrators"][demo] = result
        goal = TARGETS.get(demo)
        if goal is not None:
            report["targets"][f"{demo} ot >= {goal:.2f}"] = {
                "measured": round(result["ot"], 3),
                "met": result["ot"] >= goal,
            }
        for other in ("tcc", "frame_centroid"):
            report["targets"][f"{demo} ot > {other}"] = {
                "measured": [round(result["ot"], 3), round(result[other], 3)],
                "met": result["ot"] > result[other],
            }
        print(demo, json.dumps({m: round(result[m], 3) for m in ("ot", "tcc", "frame_centroid")}), flush=True)
    # What the primary figures are of (``whitened`` per demonstrator when read off the runs).
    report["whitened"] = sorted({r["whitened"] for r in report["demonstrators"].values()}) == [True]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
