"""Imagined pairs with every retrieval miss corrected: how far better retrieval alone would go.

Takes a RHyME policy run's Imagine-Demo answers (``RUN/prompts/imagined-<metric>.json``) and
replaces each segment's clip whose tasks miss the task the robot spends most of that segment
on (``imagined_pairs.dominant_task``) by the nearest clip, by the same metric, among the play
clips that show that task. Segments stay as Imagine-Demo cut them, so what remains between
this policy and OraclePairing is the segmentation and the play clips, not the retrieval.
The result seeds a new policy run's prompt cache; training it reads the corrected prompts:

    python benchmarks/corrected_pairs.py --policy runs/reproduce-small-2/policies/sphere-medium/rhyme-ot \\
        --store runs/reproduce-small-2/stores/sphere-medium --encoder runs/reproduce-small-2/encoders/sphere-medium \\
        --data data/small --out runs/corrected/sphere-medium-rhyme-ot
    rhyme policy train --preset small --mode rhyme-ot --data data/small \\
        --encoder runs/reproduce-small-2/encoders/sphere-medium --demonstrator sphere-medium \\
        --store runs/reproduce-small-2/stores/sphere-medium --out runs/corrected/sphere-medium-rhyme-ot

Labels are read here only, to build the ablation; the product's training never reads them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from imagined_pairs import dominant_task  # noqa: E402

from retrieval.embeddings import normalise_batch  # noqa: E402
from retrieval.imagine import imagine_demo  # noqa: E402
from retrieval.index import ClipIndex  # noqa: E402
from retrieval.resample import resample_frames  # noqa: E402
from retrieval.store import ClipStore  # noqa: E402
from rhyme_common.atomic import atomic_path  # noqa: E402
from rhyme_data.dataset import KitchenDataset  # noqa: E402
from training.encoder.embed import load_embeddings  # noqa: E402
from training.policy.prompts import PROMPTS  # noqa: E402


def task_indexes(store: ClipStore, frames: int) -> dict[str, ClipIndex]:
    """One exact-search index per task over the store's clips that show it."""
    by_task: dict[str, list[str]] = {}
    for clip_id in store.clip_ids():
        for task in filter(None, (store.get(clip_id, with_embeddings=False).task or "").split("+")):
            by_task.setdefault(task, []).append(clip_id)
    out = {}
    for task, members in by_task.items():
        clips = np.stack([resample_frames(z, frames) for z in store.fetch_embeddings(members)])
        out[task] = ClipIndex.from_arrays(normalise_batch(clips), members, frames_per_clip=frames)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", type=Path, required=True, help="A rhyme-ot / rhyme-tcc policy run.")
    p.add_argument("--store", type=Path, required=True, help="The play store it retrieved from.")
    p.add_argument("--encoder", type=Path, required=True)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--metric", default="ot", choices=("ot", "tcc"))
    p.add_argument("--out", type=Path, required=True, help="New policy run folder (its prompt cache).")
    args = p.parse_args()

    answers = json.loads((args.policy / PROMPTS / f"imagined-{args.metric}.json").read_text())
    segments = {ep.path: ep.segments for ep in KitchenDataset(args.data).episodes("robot")}
    robot = load_embeddings(args.encoder, args.data, "robot")
    prompts, corrected, replaced, total = {}, {}, 0, 0
    with ClipStore(args.store, read_only=True) as store:
        frames = answers[next(iter(answers))].get("frames_per_segment", 30)
        indexes = task_indexes(store, frames)
        for episode, answer in sorted(answers.items()):
            new_segments = []
            for seg in answer["segments"]:
                truth = dominant_task(segments[episode], seg["start"], seg["end"])
                total += 1
                if truth not in (seg.get("task") or "").split("+"):
                    chunk = robot[episode][seg["start"] : seg["end"]]
                    hit = imagine_demo(
                        indexes[truth], chunk, segments=1, frames_per_segment=frames, metric=args.metric
                    )
                    seg = {**seg, "clip_id": hit.segments[0].clip_id, "task": truth, "corrected": True}
                    replaced += 1
                new_segments.append(seg)
            corrected[episode] = {**answer, "segments": new_segments}
            prompts[episode] = np.concatenate(store.fetch_embeddings([s["clip_id"] for s in new_segments]))
    folder = args.out / PROMPTS
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"imagined-{args.metric}.json").write_text(json.dumps(corrected, indent=1) + "\n")
    with atomic_path(folder / f"imagined-{args.metric}.npz", suffix=".npz") as tmp:
        np.savez(tmp, **prompts)
    print(
        json.dumps({"episodes": len(prompts), "segments": total, "corrected": replaced, "out": str(folder)})
    )


if __name__ == "__main__":
    main()
