"""Retrieval accuracy of one encoder per demonstrator, with figures: ``docs/results/encoder-small.json``.

For each ``--run DEMONSTRATOR=RUN``: ``rhyme encoder eval``'s figures (OT / TCC / frame-level
top-1, OT confusion, k-NN embodiment purity, prototype overlap, paired-frame match, t-SNE
and OT-cost PNGs) on the embeddings the run serves (whitened when ``--whiten``, the
``small`` preset's choice), the raw embeddings' OT / TCC / centroid top-1 beside them, the
run's training summary (steps, seconds, first and last losses) and the issue's targets.

    python benchmarks/encoder_report.py --data data/small --whiten \\
        --run sphere-easy=runs/enc-spread-c --run sphere-medium=runs/enc-med-c --run sphere-hard=runs/enc-hard-c \\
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

    from training.encoder.evaluate import evaluate_run, worst_confusions

    card = json.loads((args.data / "card.json").read_text())
    report: dict = {
        "dataset": str(args.data),
        "generator_version": card.get("generator_version"),
        "whitened": args.whiten,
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
        raw = evaluate_run(run_path, args.data, [demo], whiten=False, diagnostics=False)[demo]
        result["raw"] = {m: raw[m] for m in ("ot", "tcc", "frame_centroid", "frame_best")}
        worst = worst_confusions(result.get("ot_confusion", {}))
        result["ot_worst_rows"] = {task: [other, round(share, 3)] for task, (other, share) in worst.items()}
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
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
