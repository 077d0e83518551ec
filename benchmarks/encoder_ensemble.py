"""Do encoders trained apart outvote each other's swaps? Members against their ensemble.

For each demonstrator, joins the given finished encoder runs (one config, seeds apart) into
an ensemble run (``rhyme encoder ensemble``; ``training/encoder/ensemble.py``) under
``--runs``, and scores every member and the ensemble on the same retrieval: the robot's
task segments against the demonstrator's play clips, per-embodiment whitened, OT / TCC /
frame-centroid top-1 (``rhyme encoder eval --whiten``). Writes ``--out`` (JSON) and a bar
chart beside it (``.png``). An ensemble directory that exists is reused.

    python benchmarks/encoder_ensemble.py --data data/small --runs runs/ensembles \\
        --member sphere-easy=runs/enc-easy-s0 --member sphere-easy=runs/enc-easy-s1 \\
        --out docs/results/encoder-ensemble.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

METHODS = ("ot", "tcc", "frame_centroid")


def score(run: Path, data: Path, demonstrator: str) -> dict[str, Any]:
    from training.encoder.evaluate import evaluate_run
    from training.encoder.model import load_encoder

    t0 = time.perf_counter()
    result = evaluate_run(run, data, [demonstrator], diagnostics=False, whiten=True)[demonstrator]
    _, cfg, step = load_encoder(run)
    return {
        "run": str(run),
        "members": cfg.members,
        "step": step,
        **{m: round(result[m], 4) for m in METHODS},
        "clip_separability": round(result["clip_separability"], 4),
        "queries": result["queries"],
        "ot_confusion": result["ot_confusion"],
        "eval_seconds": round(time.perf_counter() - t0, 1),
    }


def ensemble_row(data: Path, demonstrator: str, runs: list[Path], folder: Path) -> dict[str, Any]:
    from training.encoder.ensemble import ensemble_from_runs
    from training.runs import RunDir

    out = folder / demonstrator
    if not RunDir(out).has_config():
        ensemble_from_runs(runs, out)
    members = [score(r, data, demonstrator) for r in runs]
    for row in members:
        print(f"[ensemble] {demonstrator} member {row['run']}: OT {row['ot']:.3f}", flush=True)
    joined = score(out, data, demonstrator)
    print(f"[ensemble] {demonstrator} ensemble of {len(runs)}: OT {joined['ot']:.3f}", flush=True)
    return {"members": members, "ensemble": joined}


def plot(result: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demos = list(result["demonstrators"])
    fig, ax = plt.subplots(figsize=(2.6 * len(demos) + 1.5, 3.6))
    for i, demo in enumerate(demos):
        row = result["demonstrators"][demo]
        bars = [m["ot"] for m in row["members"]] + [row["ensemble"]["ot"]]
        xs = [i + (j - (len(bars) - 1) / 2) * 0.22 for j in range(len(bars))]
        colours = ["#9db4c8"] * len(row["members"]) + ["#1f5f8b"]
        ax.bar(xs, bars, width=0.2, color=colours)
        for x, v in zip(xs, bars, strict=True):
            ax.text(x, v + 0.01, f"{v:.2f}", ha="center", fontsize=7)
    ax.set_xticks(range(len(demos)), demos)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("OT top-1 (whitened)")
    ax.set_title("Members (light) and their ensemble (dark)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--member", action="append", required=True, help="DEMONSTRATOR=RUN (two or more each).")
    ap.add_argument(
        "--runs", type=Path, required=True, help="Where the ensemble runs are made (per demonstrator)."
    )
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    members: dict[str, list[Path]] = defaultdict(list)
    for item in args.member:
        demo, sep, run = item.partition("=")
        if not sep or not run:
            ap.error(f"--member {item!r}: expected DEMONSTRATOR=RUN")
        members[demo].append(Path(run))
    short = [d for d, runs in members.items() if len(runs) < 2]
    if short:
        ap.error(f"an ensemble needs two or more runs: {', '.join(short)}")
    result: dict[str, Any] = {
        "data": str(args.data),
        "whitened": True,
        "demonstrators": {d: ensemble_row(args.data, d, runs, args.runs) for d, runs in members.items()},
        "command": "python benchmarks/encoder_ensemble.py " + shlex.join(sys.argv[1:]),
        "measured": time.strftime("%Y-%m-%d"),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    plot(result, args.out.with_suffix(".png"))
    print(
        json.dumps(
            {
                d: {"members": [m["ot"] for m in r["members"]], "ensemble": r["ensemble"]["ot"]}
                for d, r in result["demonstrators"].items()
            }
        )
    )


if __name__ == "__main__":
    main()
