"""``rhyme reproduce-q5``: the paper's Q5 end to end. How much task recall do paired clips buy?

    base encoder (unpaired) -> one fine-tune per paired share (``rhyme encoder q5``)
        -> per share: embeddings, play store, RHyME-OT policy, evaluation -> q5.json, q5.png

Each share's policy is trained exactly as the reproduction trains RHyME-OT, with that share's
encoder imagining the pairs and embedding the prompts, so the curve isolates the encoder.
The base encoder is the reproduction's (``RUN/encoders/<demo>/``): pointing ``--out`` at a
finished ``rhyme reproduce`` run reuses it. Layout, every stage skipped when done::

    RUN/encoders/<demo>/                        the unpaired base encoder
    RUN/q5/<demo>/encoders/share-NNN/           fine-tuned encoders (NNN: the share in percent)
    RUN/q5/<demo>/stores/share-NNN/             their play stores
    RUN/q5/<demo>/policies/share-NNN/           RHyME-OT policies
    RUN/q5/<demo>/eval/share-NNN.json           evaluations (demonstrator prompts)
    RUN/q5/<demo>/q5.json, q5.png, encoders.json, encoders.png
"""

from __future__ import annotations

import json
from pathlib import Path

from training.encoder.q5 import SHARES, paired_share_curve, share_run
from training.evaluation.summary import pool_seeds
from training.reproduce import (
    ReproduceConfig,
    embed_for_policies,
    log,
    run_policy_jobs,
    stage_data,
    stage_encoder,
    stage_eval,
    stage_store,
)
from training.stage_times import StageTimes

MODE = "rhyme-ot"


def reproduce_q5(
    cfg: ReproduceConfig,
    out: str | Path,
    data: str | Path | None = None,
    demonstrator: str = "sphere-hard",
    shares: tuple[float, ...] = SHARES,
    finetune_steps: int = 500,
    task_weight: float = 1.0,
    progress: bool = True,
) -> dict:
    """Run (or resume) Q5 for one demonstrator under ``out``; returns the curve document.

    ``{"shares", "task_recall", "task_recall_stderr", "task_imprecision", "trials",
    "encoder_ot", ...}``: one entry per share, in the order of ``shares`` (sorted).
    """
    from training.report import plot_q5

    run = Path(out)
    root = run / "q5" / demonstrator
    root.mkdir(parents=True, exist_ok=True)
    clock = StageTimes(root / "timings.json")
    with clock.stage("data"):
        data_dir = stage_data(cfg, run, Path(data) if data else None, progress)
    with clock.stage("encoder/base"):
        base = stage_encoder(cfg, run, data_dir, demonstrator, progress)
    with clock.stage("encoders/fine-tune"):
        encoders = paired_share_curve(
            base,
            data_dir,
            demonstrator,
            root / "encoders",
            shares,
            finetune_steps,
            task_weight,
            figure=root / "encoders.png",
            progress=progress,
        )
    (root / "encoders.json").write_text(json.dumps(encoders, indent=2) + "\n")
    jobs = {}
    with clock.stage("stores"):
        for share in encoders["shares"]:
            encoder = share_run(root / "encoders", share)
            name = encoder.name
            embed_for_policies(encoder, data_dir, demonstrator, progress)
            store = stage_store(run, data_dir, encoder, demonstrator, out=root / "stores" / name)
            jobs[name] = dict(
                cfg=cfg,
                run=run,
                data=data_dir,
                encoder=encoder,
                store=store,
                demo=demonstrator,
                mode=MODE,
                out=root / "policies" / name,
            )
    with clock.stage("policies"):
        policies = run_policy_jobs(cfg.policy_jobs, jobs, progress)
    cells = []
    with clock.stage("eval"):
        for name, policy in policies.items():
            path = root / "eval" / f"{name}.json"
            res = stage_eval(
                cfg,
                run,
                data_dir,
                jobs[name]["encoder"],
                policy,
                demonstrator,
                MODE,
                demonstrator,
                progress,
                path,
            )
            cells.append(pool_seeds({0: res}))
    document = {
        "demonstrator": demonstrator,
        "mode": MODE,
        "shares": encoders["shares"],
        "task_recall": [c["task_recall"] for c in cells],
        "task_recall_stderr": [c["diagnostics"].get("task_recall_stderr") for c in cells],
        "task_imprecision": [c["task_imprecision"] for c in cells],
        "trials": cells[0]["trials"] if cells else 0,
        "encoder_ot": encoders["ot"],
        "encoder_tcc": encoders["tcc"],
        "finetune_steps": finetune_steps,
        "task_weight": task_weight,
        "base_encoder": str(base),
        "config": cfg.to_dict(),
        "wall_time_s": clock.wall_time_s,
        "stage_seconds": dict(clock.stages),
    }
    (root / "q5.json").write_text(json.dumps(document, indent=2) + "\n")
    plot_q5(document, root / "q5.png")
    log(f"q5 done: {root / 'q5.json'}")
    return document
