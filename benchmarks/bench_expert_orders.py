"""The scripted expert on the task orders it accepts, drawn at random from all of them.

Every ordered composition of ``--length`` distinct tasks that ``sim.expert.check_order``
accepts is a candidate; ``--orders`` of them (a seeded draw; 0: all) run on ``--seeds``
unseen seeds each. Reports the per-order sequence success and the worst per-task success.

    python benchmarks/bench_expert_orders.py --orders 40 --seeds 3000-3004 --out runs/bench_expert_orders.json
    python benchmarks/bench_expert_orders.py --length 2 --orders 0 --seeds 2000-2002 --out runs/bench_expert_pairs.json
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm


def one(job: tuple[tuple[str, ...], int]) -> tuple[tuple[str, ...], int, list[bool]]:
    from sim.expert import run_expert

    tasks, seed = job
    _, final = run_expert(list(tasks), seed=seed)
    return tasks, seed, [t in final for t in tasks]


def main() -> None:
    from sim.expert import check_order
    from sim.tasks import TASK_NAMES

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--length", type=int, default=4, help="tasks per order")
    ap.add_argument("--orders", type=int, default=40, help="orders to draw (0: every accepted one)")
    ap.add_argument("--seeds", default="3000-3004", help="a range A-B")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("runs/bench_expert_orders.json"))
    args = ap.parse_args()
    lo, hi = (int(v) for v in args.seeds.split("-"))
    accepted = []
    for order in itertools.permutations(TASK_NAMES, args.length):
        with contextlib.suppress(ValueError):  # refused orders are not run
            accepted.append(tuple(check_order(list(order))))
    rng = np.random.default_rng(0)
    n = len(accepted) if args.orders <= 0 else min(args.orders, len(accepted))
    picked = [accepted[i] for i in rng.choice(len(accepted), size=n, replace=False)]
    jobs = [(o, s) for o in picked for s in range(lo, hi + 1)]
    results: dict[tuple[str, ...], list[list[bool]]] = {}
    with ProcessPoolExecutor(args.workers) as pool:
        for order, _, ok in tqdm(pool.map(one, jobs), total=len(jobs), desc="expert orders"):
            results.setdefault(order, []).append(ok)
    rows = []
    for order, oks in results.items():
        arr = np.asarray(oks)
        rows.append(
            {
                "order": list(order),
                "sequence_success": float(arr.all(axis=1).mean()),
                "per_task": dict(zip(order, arr.mean(axis=0).round(3).tolist(), strict=True)),
            }
        )
    doc = {
        "accepted_orders": len(accepted),
        "refused_orders": math.perm(len(TASK_NAMES), args.length) - len(accepted),
        "orders_run": len(rows),
        "seeds": args.seeds,
        "episodes": len(jobs),
        "min_sequence_success": min(r["sequence_success"] for r in rows),
        "mean_sequence_success": float(np.mean([r["sequence_success"] for r in rows])),
        "min_per_task": min(min(r["per_task"].values()) for r in rows),
        "orders": sorted(rows, key=lambda r: r["sequence_success"]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps({k: v for k, v in doc.items() if k != "orders"}, indent=2))
    for r in doc["orders"][:5]:
        print(r["sequence_success"], r["order"])


if __name__ == "__main__":
    main()
