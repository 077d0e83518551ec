"""How Imagine-Demo's windows cap the imagined demos, with the encoder and with the object state.

Imagine-Demo (the reference's, ``retrieval.imagine``) cuts a robot episode into ``k = 4`` equal
chunks and answers each with the play clip nearest under OT. A sphere-hard clip shows two tasks
at once, so a chunk that shows one robot task, answered by a clip that shows it, brings a second
task as well, often not one of the robot's. This benchmark answers the same robot episodes under
other windows, each written ``K`` or ``K:W``: ``K`` equal chunks, each widened by ``W`` times
its length on either side (clipped to the episode; ``4:1`` queries three chunks' worth of frames
around each of four centres). Every scheme is answered twice, by the encoder's embeddings
(``RUN/encoders/D``, the served ones) and by the object state (``state_embeddings``, the state
oracle), and scored as ``imagined_pairs.score_run`` scores a run (``episodes_complete``: the share
of episodes whose imagined demo shows exactly the robot's tasks). ``--hub-k K`` answers the
encoder's windows once more by CSLS (``imagined_pairs.ot_answers``: each clip's distance less
its mean distance to its K nearest queries), which takes the pull of "hub" clips away.

    python benchmarks/imagine_windows.py --run runs/reproduce-small --data data/small \\
        --demonstrator sphere-hard --windows 4,2,3,4:0.5,4:1 --hub-k 20 --out docs/results/imagine-windows.json

Windows change what the policy is prompted with; this measures the retrieval side only.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from _results import command_line, emit
from encoder_state_probe import state_embeddings
from imagined_pairs import clip_task_sets, ot_answers, score_run

from retrieval.resample import segment_bounds
from rhyme_data.dataset import KitchenDataset
from training.encoder.embed import load_embeddings


def parse_window(text: str) -> tuple[int, float]:
    """``"4"`` -> ``(4, 0.0)``, ``"4:1"`` -> ``(4, 1.0)``: chunks and widening on either side."""
    chunks, _, widen = text.partition(":")
    try:
        k, w = int(chunks), float(widen or 0)
    except ValueError:
        k, w = 0, 0.0
    if k < 1 or w < 0:
        raise ValueError(f"window {text!r}: want K >= 1 chunks and a widening W >= 0 (K or K:W)")
    return k, w


def windows(length: int, chunks: int, widen: float) -> list[tuple[int, int]]:
    """Imagine-Demo's ``chunks`` spans of ``[0, length)`` (``segment_bounds``), each grown by
    ``widen`` x its length on both sides and clipped to the episode; ``widen = 0`` is its own chop."""
    spans = []
    for start, end in segment_bounds(length, chunks):
        grow = int((end - start) * widen)
        spans.append((max(0, start - grow), min(length, end + grow)))
    return spans


def measure(
    ds: KitchenDataset, emb: dict, demonstrator: str, schemes: list[str], hub_k: int = 0
) -> dict[str, dict]:
    """``{scheme: score_run scores}`` for one set of embeddings over every robot episode
    (``hub_k``: CSLS over that many nearest queries, 0 for Imagine-Demo's top-1)."""
    robot = {ep.path: ep.segments for ep in ds.episodes("robot")}
    clips = [ep.path for ep in ds.episodes("play", demonstrator)]
    tasks = clip_task_sets(ds, demonstrator)
    out = {}
    for scheme in schemes:
        k, w = parse_window(scheme)
        chunks = {episode: windows(len(emb[episode]), k, w) for episode in robot}
        out[scheme] = score_run(ot_answers(emb, clips, chunks, hub_k=hub_k), robot, tasks)
        print(f"{scheme}: {out[scheme]}", file=sys.stderr, flush=True)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, required=True, help="A `rhyme reproduce` output folder.")
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--demonstrator", default="sphere-hard")
    p.add_argument("--windows", default="4,2,3,4:0.5,4:1", help="Comma-separated K or K:W schemes.")
    p.add_argument(
        "--hub-k", type=int, default=0, help="Also answer the encoder's windows by CSLS over K queries."
    )
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    schemes = [s for s in args.windows.split(",") if s]
    for scheme in schemes:
        parse_window(scheme)  # a bad scheme fails before any embedding is read
    ds = KitchenDataset(args.data)
    encoder = args.run / "encoders" / args.demonstrator
    emb = load_embeddings(encoder, args.data, "robot")
    emb.update(load_embeddings(encoder, args.data, "play", args.demonstrator))
    report = {
        "command": command_line("imagine_windows.py"),
        "demonstrator": args.demonstrator,
        "encoder": measure(ds, emb, args.demonstrator, schemes),
        "state_oracle": measure(ds, state_embeddings(ds, args.demonstrator), args.demonstrator, schemes),
    }
    if args.hub_k > 0:
        report["hub_k"] = args.hub_k
        report["encoder_csls"] = measure(ds, emb, args.demonstrator, schemes, hub_k=args.hub_k)
    emit(report, args.out)


if __name__ == "__main__":
    main()
