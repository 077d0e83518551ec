"""How often Imagine-Demo's imagined pairs show the task the robot was doing.

For each rhyme policy run of a reproduction, every imagined segment (a fixed-length window
of a robot episode and the play clip retrieved for it) is scored against the robot's own
segment labels: a hit when the clip's task(s) include the task the robot spends most of
that window on. Chance is the share of play clips that would hit at random.

Per episode, ``episodes_complete`` is the share of robot episodes whose imagined demo shows
exactly the robot's tasks, none missing and none extra (as sets: sphere-hard's clips show two
at once), and ``chop_bound`` the share whose segments' dominant tasks cover the robot's
tasks: the ceiling the segmentation alone sets, had every clip been a hit. Equal segments
that are too few drop a short task between two long ones, so the imagined demo omits a task
the robot then does. ``pool_bound`` is the share for which the play pool holds one clip per
segment that shows that segment's dominant task and, all together, exactly the robot's tasks:
the ceiling the chunks and the pool set together, had every clip been a hit. With one task per
clip it is ``chop_bound`` (wherever every task has a clip); with two (sphere-hard) a hit brings
a second task that must be one of the robot's too.

``clips_used`` counts the distinct play clips the answers name and ``top10_share`` the share
of segments the ten most retrieved of them answer: a few "hub" clips near every query make
the imagined demos alike, whatever the robot did.

With ``--state-oracle`` each demonstrator also gets ``state_oracle``: the same chunks of the
same episodes answered by the same OT over the object state instead of the encoder's embeddings
(``encoder_state_probe.state_embeddings``), what an encoder that kept exactly the object state
would imagine: the ceiling these scores have under Imagine-Demo's equal chunks.

With ``--keep 0.25,0.5`` each run is scored again on the episodes a policy trained with
``imagine_keep`` would use: the share Imagine-Demo is surest of (lowest largest-segment
distance, ``training.policy.prompts.confident_episodes``).

    python benchmarks/imagined_pairs.py --run runs/reproduce-small --data data/small --out runs/imagined-pairs.json

A `rhyme reproduce-combine` folder needs no ``--data``: its ``sources.json`` names each
demonstrator's run and dataset.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

from _results import command_line, emit

from rhyme_data.dataset import KitchenDataset
from training.policy.prompts import clip_id_of, confident_episodes


def dominant_task(segments: list[tuple[str, int, int]], start: int, end: int) -> str:
    """The labelled task covering most of frames ``[start, end)``."""
    overlap = Counter()
    for task, s, e in segments:
        overlap[task] += max(0, min(e, end) - max(s, start))
    return overlap.most_common(1)[0][0]


def pool_can_show_exactly(truths: list[str], robot_tasks: set[str], task_sets: set[frozenset[str]]) -> bool:
    """Whether one clip per segment, the ``i``-th showing ``truths[i]``, can together show exactly
    ``robot_tasks``: each pick must lie inside ``robot_tasks`` and the picks must cover it."""
    options = [[t for t in task_sets if truth in t and t <= robot_tasks] for truth in truths]
    reachable: set[frozenset[str]] = {frozenset()}
    for picks in options:  # the unions the first segments' picks can reach; at most 2^|robot_tasks|
        reachable = {shown | pick for shown in reachable for pick in picks}
    return frozenset(robot_tasks) in reachable


def score_run(answers: dict, robot_segments: dict, clip_tasks: dict[str, set[str]]) -> dict:
    hits, total, chance = 0, 0, 0.0
    complete = bound = pool = 0
    task_sets = {frozenset(t) for t in clip_tasks.values()}
    used: Counter = Counter()
    for episode, answer in answers.items():
        shown: set[str] = set()
        truths: list[str] = []
        for seg in answer["segments"]:
            truth = dominant_task(robot_segments[episode], seg["start"], seg["end"])
            hits += truth in clip_tasks[seg["clip_id"]]
            chance += sum(truth in t for t in clip_tasks.values()) / len(clip_tasks)
            total += 1
            shown |= clip_tasks[seg["clip_id"]]
            used[seg["clip_id"]] += 1
            truths.append(truth)
        robot_tasks = {task for task, _, _ in robot_segments[episode]}
        complete += shown == robot_tasks
        bound += set(truths) == robot_tasks
        pool += pool_can_show_exactly(truths, robot_tasks, task_sets)
    return {
        "segments": total,
        "task_hit_rate": hits / total,
        "chance": chance / total,
        "episodes_complete": complete / len(answers),
        "chop_bound": bound / len(answers),
        "pool_bound": pool / len(answers),
        "clips_used": len(used),
        "top10_share": sum(n for _, n in used.most_common(10)) / total,
    }


def ot_answers(
    emb: dict, clips: list[str], chunks: dict[str, list[tuple[int, int]]], frames: int = 30, hub_k: int = 0
) -> dict:
    """Each episode's chunks ``[start, end)`` answered by OT top-1 over ``clips``, every sequence
    of ``emb`` (``{episode path: [T, D]}``, robot episodes and play clips) resampled to ``frames``
    as Imagine-Demo does, rows unit-normalised (the OT cost is the cosine distance):
    ``{episode: {"segments": [{"start", "end", "clip_id"}]}}``.

    ``hub_k > 0`` answers by CSLS instead (cross-domain similarity local scaling, Conneau et al.
    2018) over every chunk at once: ``argmin_c d(q, c) - r_c``, with ``r_c`` the mean of clip
    ``c``'s ``hub_k`` smallest distances to the queries, so a clip near every query (a hub)
    loses its pull. Not Imagine-Demo's: it needs the whole batch of queries."""
    import numpy as np

    from retrieval.distances.ot import sinkhorn_distances
    from retrieval.resample import resample_frames

    emb = {path: z / np.linalg.norm(z, axis=1, keepdims=True) for path, z in emb.items()}
    pool = np.stack([resample_frames(emb[path], frames) for path in clips])
    keys = [(episode, start, end) for episode, spans in chunks.items() for start, end in spans]
    dist = np.stack([sinkhorn_distances(resample_frames(emb[e][a:b], frames), pool) for e, a, b in keys])
    if hub_k > 0:
        dist = dist - np.sort(dist, axis=0)[: min(hub_k, len(dist))].mean(axis=0)
    out: dict = {episode: {"segments": []} for episode in chunks}
    for (episode, start, end), best in zip(keys, dist.argmin(axis=1), strict=True):
        out[episode]["segments"].append({"start": start, "end": end, "clip_id": clip_id_of(clips[int(best)])})
    return out


def state_oracle_answers(ds: KitchenDataset, answers: dict, demonstrator: str, frames: int = 30) -> dict:
    """``answers``' chunks (same episodes, same ``[start, end)``) retrieved by OT top-1 over the
    state embeddings of every play clip, each sequence resampled to ``frames`` as Imagine-Demo does."""
    from encoder_state_probe import state_embeddings

    clips = [ep.path for ep in ds.episodes("play", demonstrator)]
    chunks = {e: [(seg["start"], seg["end"]) for seg in a["segments"]] for e, a in answers.items()}
    return ot_answers(state_embeddings(ds, demonstrator), clips, chunks, frames)


def clip_task_sets(ds: KitchenDataset, demonstrator: str) -> dict[str, set[str]]:
    """``{clip id: the tasks the play clip shows}`` for one demonstrator's play split."""
    return {clip_id_of(ep.path): set(ep.tasks) for ep in ds.episodes("play", demonstrator)}


def demonstrator_runs(run: Path, data: Path | None) -> list[tuple[str, Path, Path]]:
    """``(demonstrator, its policies' folder, its dataset)`` for each demonstrator of ``run``:
    a `rhyme reproduce` folder (on ``data``), or a `rhyme reproduce-combine` one, whose
    ``sources.json`` names each demonstrator's run and dataset."""
    if (run / "sources.json").is_file():
        sources = json.loads((run / "sources.json").read_text())
        return [(d, Path(s["run"]) / "policies" / d, Path(s["data"])) for d, s in sources.items()]
    if data is None:
        raise SystemExit(f"--data is needed: {run} is not a `rhyme reproduce-combine` folder")
    return [(d.name, d, data) for d in sorted((run / "policies").iterdir())]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, required=True, help="A `rhyme reproduce` (or -combine) output folder.")
    p.add_argument("--data", type=Path, help="The run's dataset (a combined run names its own).")
    p.add_argument("--out", type=Path)
    p.add_argument("--state-oracle", action="store_true", help="Score the state oracle's answers too.")
    p.add_argument("--keep", default="", help="Comma-separated shares of surest episodes to score too.")
    args = p.parse_args()
    keeps = [float(k) for k in args.keep.split(",") if k]
    report: dict = {"command": command_line("imagined_pairs.py")}
    for demo, demo_dir, data in demonstrator_runs(args.run, args.data):
        ds = KitchenDataset(data)
        robot_segments = {ep.path: ep.segments for ep in ds.episodes("robot")}
        clip_tasks = clip_task_sets(ds, demo)
        for answers_file in sorted(demo_dir.glob("rhyme-*/prompts/imagined-*.json")):
            mode = answers_file.parents[1].name
            answers = json.loads(answers_file.read_text())
            scores = score_run(answers, robot_segments, clip_tasks)
            for keep in keeps:
                kept = confident_episodes(answers, keep)
                scores[f"keep_{keep:g}"] = score_run(
                    {e: a for e, a in answers.items() if e in kept}, robot_segments, clip_tasks
                )
            report.setdefault(demo, {})[mode] = scores
            if args.state_oracle and mode == "rhyme-ot":
                oracle = state_oracle_answers(ds, answers, demo)
                report[demo]["state_oracle"] = score_run(oracle, robot_segments, clip_tasks)
    emit(report, args.out)


if __name__ == "__main__":
    main()
