"""Rebuild the ``docs/results/`` files that gather several runs into one, from those runs' outputs.

Each sub-command writes one file, in that file's schema, from the run folders and JSON files
the earlier commands left (nothing is trained or evaluated here). Inputs:

* a policy evaluation is ``rhyme policy eval ... --out X.json``: ``task_recall``,
  ``task_imprecision``, ``trials``, ``diagnostics`` and ``per_trial`` (each trial with
  ``prompted``, ``completed``, ``attempted``, ``recall``, ``checkpoint_step``);
* an encoder evaluation is what ``rhyme encoder eval --encoder RUN --data DATA --json``
  prints, saved as a file: ``{demonstrator: {"ot", "tcc", ..., "centroid_cosine"}}``;
* imagined-pair scores are ``benchmarks/imagined_pairs.py``'s ``--out``: ``{demo: {mode: scores}}``.

The document gets a ``command`` key: this script's command line, as invoked. Sub-commands and
the files they write (the exact invocations are each file's ``command``):

    whitening-ablation       docs/results/whitening-ablation.json
    encoder-seeds            docs/results/encoder-seeds-raw.json
    imagined-ablation        docs/results/imagined-ablation.json
    imagined-keep            docs/results/imagined-keep.json
    paired-bound             docs/results/encoder-hard-paired-bound.json
    reproduce-diagnostics    docs/results/reproduce-small-diagnostics-2026-12-14.json
    encoder-small            docs/results/encoder-small-2026-12-14.json

e.g. ``python benchmarks/collect_results.py whitening-ablation --whitened runs/reproduce-small-2
--raw runs/nowhiten --raw-encoder-eval sphere-easy=runs/nowhiten/enc-sphere-easy/eval.json ...
--out docs/results/whitening-ablation.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import shlex
import shutil
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
SCRIPT = "benchmarks/collect_results.py"
DEMONSTRATORS = ("sphere-easy", "sphere-medium", "sphere-hard")

# The figures of one policy evaluation that the gathered files quote, in their order.
CELL_FIGURES = (
    "task_recall",
    "task_recall_stderr",
    "task_imprecision",
    "tasks_completed_per_trial",
    "first_task_attempted",
    "prompt_specific_recall",
)
# The alignment figures of an encoder evaluation that encoder-seeds-raw.json quotes.
ENCODER_FIGURES = (
    "centroid_cosine",
    "ot",
    "tcc",
    "frame_centroid",
    "knn_purity",
    "prototype_overlap",
    "paired_match",
)


# ---------------------------------------------------------------------------------------------
# Reading inputs


def read_json(path: str | Path) -> Any:
    """The JSON document at ``path`` (a clear error naming the path when it is missing)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such input (see {SCRIPT} --help for what writes it)")
    return json.loads(path.read_text())


def pairs(items: Iterable[str] | None) -> dict[str, str]:
    """``["a=x", "b=y"]`` -> ``{"a": "x", "b": "y"}`` (the ``KEY=PATH`` options)."""
    out: dict[str, str] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"expected KEY=VALUE, got {item!r}")
        out[key] = value
    return out


def common(values: Iterable[Any], what: str) -> Any:
    """The one value every input agrees on (``what`` names it in the error otherwise)."""
    found = set(values)
    if len(found) != 1:
        raise ValueError(f"the inputs disagree on {what}: {sorted(found, key=str)}")
    return found.pop()


def rounded(value: Any, digits: int | None) -> Any:
    """``value`` rounded to ``digits`` (floats only; ``None`` keeps every digit)."""
    return round(value, digits) if digits is not None and isinstance(value, float) else value


def encoder_figures(path: str | Path, demonstrator: str) -> dict:
    """One demonstrator's entry of a saved ``rhyme encoder eval --json`` output."""
    document = read_json(path)
    if demonstrator not in document:
        raise KeyError(f"{path}: no encoder evaluation of {demonstrator!r} (it has {sorted(document)})")
    return document[demonstrator]


# ---------------------------------------------------------------------------------------------
# Policy evaluations


def trial_figures(trials: Sequence[Mapping]) -> dict[str, float | None]:
    """The per-trial figures of ``CELL_FIGURES`` (but recall and imprecision) over ``trials``.

    Computed here from the stored trials, with the definitions the gathered files were written
    with, so that an evaluation written before a figure existed still yields it:
    ``task_recall_stderr`` is the standard error of the mean recall (sample variance / n);
    ``prompt_specific_recall`` is mean recall minus the mean recall each rollout would score
    against the other compositions prompted in the evaluation (None with fewer than two).
    """
    n = len(trials)
    recalls = [float(t["recall"]) for t in trials]
    mean = sum(recalls) / n
    var = sum((r - mean) ** 2 for r in recalls) / (n - 1) if n > 1 else 0.0
    compositions = sorted({tuple(t["prompted"]) for t in trials})
    specific = None
    if len(compositions) > 1:
        cross = [
            sum(_recall(c, t["completed"]) for c in compositions if c != tuple(t["prompted"]))
            / (len(compositions) - 1)
            for t in trials
        ]
        specific = mean - sum(cross) / n
    return {
        "task_recall_stderr": math.sqrt(var / n),
        "tasks_completed_per_trial": sum(len(t["completed"]) for t in trials) / n,
        "first_task_attempted": sum(t["prompted"][0] in t["attempted"] for t in trials) / n,
        "prompt_specific_recall": specific,
    }


def _recall(prompted: Sequence[str], completed: Iterable[str]) -> float:
    """Task recall of one rollout against a composition: |prompted & completed| / |prompted|."""
    return len(set(prompted) & set(completed)) / len(set(prompted))


def last_step(evaluation: Mapping) -> int | None:
    """The newest checkpoint step an evaluation ran: from its trials, else from its checkpoint
    names (``step_011000.pt``); None when it records neither."""
    steps = [t["checkpoint_step"] for t in evaluation.get("per_trial") or () if "checkpoint_step" in t]
    names = [Path(c).stem.removeprefix("step_") for c in evaluation.get("checkpoints") or ()]
    steps = steps or [int(n) for n in names if n.isdigit()]
    return max(steps) if steps else None


def cell(
    path: str | Path,
    figures: Sequence[str] = CELL_FIGURES,
    digits: int | None = 4,
    with_last_step: bool = True,
) -> dict:
    """One policy evaluation as a gathered file quotes it: ``figures``, the last checkpoint
    step and the evaluation's path (as given), each figure rounded to ``digits``."""
    evaluation = read_json(path)
    trials = evaluation.get("per_trial") or []
    derived = trial_figures(trials) if trials else evaluation.get("diagnostics", {})
    values = {**derived, "task_recall": evaluation["task_recall"]}
    values["task_imprecision"] = evaluation["task_imprecision"]
    out = {name: rounded(values.get(name), digits) for name in figures}
    if with_last_step:
        out["last_step"] = last_step(evaluation)
    out["evaluation"] = str(path)
    return out


def trials_of(paths: Iterable[str | Path]) -> int:
    """The trial count every evaluation in ``paths`` has."""
    return common((read_json(p)["trials"] for p in paths), "the number of trials")


# ---------------------------------------------------------------------------------------------
# Sub-commands: each returns the document, less its "command"

WHITENING_NOTE = (
    "same encoder weights as runs/reproduce-small-2 (whitening is fitted after training); "
    "raw = EncoderConfig.whiten false"
)
WHITENING_INPUTS = [
    "cp -r the run's encoders/DEMO as runs/nowhiten/enc-DEMO with whiten=false in config.json "
    "(checkpoints linked, the unwhitened embedding cache copied)",
    "rhyme policy train --preset small --mode MODE --data data/small --encoder runs/nowhiten/enc-DEMO "
    "--demonstrator sphere-DEMO --store runs/nowhiten/store-DEMO --seed 0 --threads 1 --quiet "
    "[--set max_minutes=0] --out runs/nowhiten/policies/sphere-DEMO/MODE",
    "rhyme policy eval --policy runs/nowhiten/policies/sphere-DEMO/MODE --encoder runs/nowhiten/enc-DEMO "
    "--data data/small --demonstrator sphere-DEMO --checkpoints 5 --workers 1 "
    "--out runs/nowhiten/eval/sphere-DEMO/MODE.json",
    "python benchmarks/imagined_pairs.py --run runs/nowhiten --data data/small",
    "full pipeline equivalent: rhyme reproduce --preset small --data data/small --out RUN "
    "--encoder-set whiten=false",
]


def whitening_ablation(args: argparse.Namespace) -> dict:
    """``RUN/eval/DEMO/MODE.json`` of the whitened and the raw run, per demonstrator and mode,
    and each raw encoder's ``centroid_cosine`` (robot vs demonstrator mean raw embedding)."""
    demos, modes = args.demonstrator or list(DEMONSTRATORS), args.mode or ["xskill", "rhyme-ot"]
    runs = {"whitened": args.whitened, "raw": args.raw}
    paths = {
        (demo, mode, variant): f"{run}/eval/{demo}/{mode}.json"
        for demo in demos
        for mode in modes
        for variant, run in runs.items()
    }
    cells: dict = {}
    for (demo, mode, variant), path in paths.items():
        cells.setdefault(demo, {}).setdefault(mode, {})[variant] = cell(path)
    imagined = read_json(args.imagined) if args.imagined else {}
    cosines = {
        demo: round(encoder_figures(path, demo)["centroid_cosine"], 3)
        for demo, path in pairs(args.raw_encoder_eval).items()
    }
    return {
        "policy_seed": args.policy_seed,
        "trials": trials_of(paths.values()),
        "note": WHITENING_NOTE,
        "cells": cells,
        "imagined_rhyme_ot": {
            demo: _rounded_scores(by_mode["rhyme-ot"])
            for demo, by_mode in imagined.items()
            if isinstance(by_mode, dict) and "rhyme-ot" in by_mode
        },
        "commands": WHITENING_INPUTS,
        "mean_embedding_cosine_robot_vs_play_raw": cosines,
    }


ENCODER_SEEDS_NOTE = (
    "raw (unwhitened) embeddings; policy seed 0; 100 trials per cell (20 held-out prompts x 5 "
    "checkpoints). Encoder seed 0 = runs/reproduce-small-2's encoders "
    "(docs/results/whitening-ablation.json); seed 1 trained here."
)
ENCODER_SEEDS_INPUTS = [
    "rhyme encoder train --preset small --data data/small --demonstrator DEMO --seed 1 --threads 1 --quiet "
    "--set whiten=false --out runs/encseeds/enc-DEMO-s1",
    "rhyme encoder eval --encoder runs/encseeds/enc-DEMO-s1 --data data/small --json",
    "rhyme policy train --preset small --mode MODE --data data/small --encoder runs/encseeds/enc-DEMO-s1 "
    "--demonstrator DEMO [--store runs/encseeds/store-DEMO-s1] --seed 0 --threads 1 --quiet "
    "--set max_minutes=0 --out runs/encseeds/pol-DEMO-s1/MODE",
    "rhyme policy eval --policy runs/encseeds/pol-DEMO-s1/MODE --encoder runs/encseeds/enc-DEMO-s1 "
    "--data data/small --demonstrator DEMO --checkpoints 5 --workers 1 --out runs/encseeds/pol-DEMO-s1/MODE.json",
]
GAP = "gap_rhyme_ot_minus_xskill"


def encoder_seeds(args: argparse.Namespace) -> dict:
    """Encoder seed 0 from the whitening ablation's raw cells; every other seed ``S`` from
    ``RUNS/enc-DEMO-sS/eval.json`` (its encoder evaluation) and ``RUNS/pol-DEMO-sS/MODE.json``."""
    demos = args.demonstrator or ["sphere-easy", "sphere-hard"]
    seed0 = read_json(args.seed0)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    out: dict = {}
    evaluations = []
    for demo in demos:
        raw = seed0["cells"][demo]
        entry = {"centroid_cosine": seed0["mean_embedding_cosine_robot_vs_play_raw"][demo]}
        entry |= {mode: raw[mode]["raw"] for mode in ("xskill", "rhyme-ot")}
        out[demo] = {"0": _with_gap(entry)}
        for seed in seeds:
            figures = encoder_figures(f"{args.runs}/enc-{demo}-s{seed}/eval.json", demo)
            entry = {name: rounded(figures.get(name), 4) for name in ENCODER_FIGURES}
            for mode in ("xskill", "rhyme-ot"):
                path = f"{args.runs}/pol-{demo}-s{seed}/{mode}.json"
                evaluations.append(path)
                entry[mode] = cell(path)
            out[demo][str(seed)] = _with_gap(entry)
    trials = common([seed0["trials"], *(read_json(p)["trials"] for p in evaluations)], "the trials")
    return {
        "note": ENCODER_SEEDS_NOTE,
        "trials": trials,
        "policy_seed": args.policy_seed,
        "encoder_seeds": out,
        "commands": ENCODER_SEEDS_INPUTS,
    }


def _with_gap(entry: dict) -> dict:
    """``entry`` with RHyME-OT's task recall minus XSkill's (4 digits)."""
    return {**entry, GAP: round(entry["rhyme-ot"]["task_recall"] - entry["xskill"]["task_recall"], 4)}


# What imagined-ablation.json and imagined-keep.json quote of each evaluation.
ABLATION_FIGURES = ("task_recall", "task_recall_stderr", "task_imprecision", "prompt_specific_recall")
ABLATION_INPUTS = [
    "rhyme policy train --preset small --mode rhyme-ot --data data/small "
    "--encoder runs/reproduce-small-2/encoders/sphere-medium --demonstrator sphere-medium "
    "--store runs/reproduce-small-2/stores/sphere-medium --seed 0 --threads 1 --quiet "
    "--set imagine_segments=8 --out runs/chops/sphere-medium-rhyme-ot-8",
    "python benchmarks/corrected_pairs.py --policy POLICY --store runs/reproduce-small-2/stores/sphere-medium "
    "--encoder runs/reproduce-small-2/encoders/sphere-medium --data data/small --out runs/corrected/NAME   "
    "(POLICY: the run's rhyme-ot for 4 segments, runs/chops/sphere-medium-rhyme-ot-8 for 8)",
    "rhyme policy train --preset small --mode rhyme-ot ... --set imagine_segments=N --out runs/corrected/NAME   "
    "(reads the corrected prompt cache)",
    "rhyme policy eval --policy RUN --encoder runs/reproduce-small-2/encoders/sphere-medium --data data/small "
    "--demonstrator sphere-medium --checkpoints 5 --workers 2 --out RUN.json",
    "python benchmarks/imagined_pairs.py --run runs/reproduce-small-2 --data data/small   "
    "(segment hit rate, episodes_complete, chop_bound)",
]


def dataset_labels(data: str | Path, demonstrator: str) -> tuple[dict, dict[str, set[str]]]:
    """The labels imagined pairs are scored against: ``({robot episode: its segments},
    {clip id: its tasks})``, as ``benchmarks/imagined_pairs.py`` reads them."""
    from rhyme_data.dataset import KitchenDataset

    ds = KitchenDataset(data)
    robot = {ep.path: ep.segments for ep in ds.episodes("robot")}
    clips = {
        f"play:{demonstrator}:{ep.path.rsplit('/', 1)[-1]}": set(ep.tasks)
        for ep in ds.episodes("play", demonstrator)
    }
    return robot, clips


def imagined_scores(policy: str | Path, labels: Callable[[], tuple[dict, dict]]) -> dict | None:
    """``imagined_pairs.score_run`` of a policy run's Imagine-Demo answers
    (``POLICY/prompts/imagined-*.json``); None for a run without imagined prompts (oracle)."""
    answers = sorted(Path(policy, "prompts").glob("imagined-*.json"))
    if not answers:
        return None
    if len(answers) > 1:
        raise ValueError(f"{policy}: several imagined prompt sets {[a.name for a in answers]}")
    sys.path.insert(0, str(HERE))
    from imagined_pairs import score_run

    robot, clips = labels()
    return score_run(json.loads(answers[0].read_text()), robot, clips)


def imagined_ablation(args: argparse.Namespace) -> dict:
    """One entry per ``--variant LABEL POLICY EVALUATION``: the evaluation's figures (every
    digit) and, for a policy with imagined prompts, how often those prompts are right."""
    cache: dict = {}

    def labels() -> tuple[dict, dict]:
        if not cache:  # read the dataset once, and only when a variant has imagined prompts
            cache["labels"] = dataset_labels(args.data, args.demonstrator)
        return cache["labels"]

    variants: dict = {}
    for label, policy, evaluation in args.variant:
        if read_json(evaluation).get("demonstrator", args.demonstrator) != args.demonstrator:
            raise ValueError(f"{evaluation}: not an evaluation of {args.demonstrator}")
        entry = cell(evaluation, ABLATION_FIGURES, digits=None, with_last_step=False)
        entry = {k: v for k, v in entry.items() if k != "evaluation"}
        scores = imagined_scores(policy, labels)
        if scores is not None:
            entry["segment_hit_rate"] = scores["task_hit_rate"]
            entry |= {k: scores[k] for k in ("episodes_complete", "chop_bound")}
        variants[label] = {**entry, "policy": policy, "evaluation": evaluation}
    return {
        "demonstrator": args.demonstrator,
        "mode": args.mode,
        "policy_seed": args.policy_seed,
        "trials": trials_of(v[2] for v in args.variant),
        "variants": variants,
        "commands": ABLATION_INPUTS,
    }


KEEP_INPUTS = [
    "python benchmarks/imagined_pairs.py --run runs/reproduce-small-2 --data data/small --keep 0.25,0.5 "
    "--out runs/bench/imagined-keep.json",
    "rhyme policy train --preset small --mode rhyme-ot --data data/small "
    "--encoder runs/reproduce-small-2/encoders/sphere-easy --demonstrator sphere-easy "
    "--store runs/reproduce-small-2/stores/sphere-easy --seed S --threads 1 --quiet --set imagine_keep=0.25 "
    "--out runs/keep/sphere-easy-ot-k25-sS",
    "rhyme policy eval --policy runs/keep/sphere-easy-ot-k25-sS --encoder runs/reproduce-small-2/encoders/sphere-easy "
    "--data data/small --demonstrator sphere-easy --checkpoints 5 --workers 2 --out runs/keep/sphere-easy-ot-k25-sS.json",
]


def _rounded_scores(scores: Mapping) -> dict:
    """Imagined-pair scores with 4 digits."""
    return {k: rounded(v, 4) for k, v in scores.items()}


def imagined_keep(args: argparse.Namespace) -> dict:
    """``imagined_pairs.py --keep`` scores regrouped as ``all`` / ``keep_<share>`` per demonstrator
    and mode, and one entry per ``--policy LABEL SEED EVALUATION`` (4 digits)."""
    imagined: dict = {}
    for demo, by_mode in read_json(args.imagined).items():
        if not isinstance(by_mode, dict):
            continue  # e.g. a "command" key, should the scores file carry one
        for mode, scores in by_mode.items():
            kept = {k: _rounded_scores(v) for k, v in scores.items() if k.startswith("keep_")}
            whole = {k: v for k, v in scores.items() if not k.startswith("keep_")}
            imagined.setdefault(demo, {})[mode] = {"all": _rounded_scores(whole), **kept}
    policies: dict = {}
    for label, seed, evaluation in args.policy:
        entry = cell(evaluation, ABLATION_FIGURES, digits=4, with_last_step=False)
        policies.setdefault(label, {})[f"seed {int(seed)}"] = entry
    return {
        "demonstrator": args.demonstrator,
        "mode": args.mode,
        "trials": trials_of(p[2] for p in args.policy),
        "imagined": imagined,
        "policies": policies,
        "commands": KEEP_INPUTS,
    }


BOUND_WHAT = (
    "sphere-hard encoders of the small preset on the robot + sphere-hard small dataset (838 robot task-pair "
    "segments x 360 play clips, chance 0.048): the fully paired upper bound (OT task-alignment loss, weight 1, "
    "on all 408 paired episodes, from scratch) against the unpaired encoder (the reproduction's, task weight 0)"
)
BOUND_DATA = "rhyme data generate --preset small --out data/small-hard --workers 2 --demonstrator sphere-hard"
BOUND_ENCODERS = {
    "paired": "rhyme encoder train --data data/small-hard --demonstrator sphere-hard --preset small "
    "--set task_weight=1 --set max_minutes=0 --threads 1 --out runs/enc-hard-paired && "
    "rhyme encoder eval --encoder runs/enc-hard-paired --data data/small-hard --json",
    "unpaired": "rhyme reproduce-q5 --preset small --data data/small-hard --out runs/reproduce-small "
    "--demonstrator sphere-hard (its base encoder, RUN/encoders/sphere-hard) && "
    "rhyme encoder eval --encoder runs/reproduce-small/encoders/sphere-hard --data data/small-hard --json",
}


def measured_on(paths: Iterable[str | Path]) -> str:
    """The UTC date the newest of ``paths`` was written: when the measurement was made."""
    newest = max(Path(p).stat().st_mtime for p in paths)
    return dt.datetime.fromtimestamp(newest, dt.UTC).date().isoformat()


def paired_bound(args: argparse.Namespace) -> dict:
    """The paired and the unpaired encoder's evaluations of ``--demonstrator``, as printed."""
    inputs = {"paired": args.paired, "unpaired": args.unpaired}
    out = {"what": BOUND_WHAT, "measured": measured_on(inputs.values()), "data_command": BOUND_DATA}
    for name, path in inputs.items():
        out[name] = {"command": BOUND_ENCODERS[name], **encoder_figures(path, args.demonstrator)}
    return out


DIAGNOSTICS_INPUTS = {
    "skill_probe_own": "python benchmarks/skill_probe.py --run runs/reproduce-small --data data/small "
    "--out runs/skill-probe-own.json",
    "skill_probe_robot": "python benchmarks/skill_probe.py --run runs/reproduce-small --data data/small "
    "--demonstrator robot --out runs/skill-probe-robot.json",
    "imagined_pairs": "python benchmarks/imagined_pairs.py --run runs/reproduce-small --data data/small "
    "--out runs/imagined-pairs.json",
    "samplers": "python benchmarks/bench_policy.py --policy runs/reproduce-small/policies/sphere-easy/xskill "
    "--encoder runs/reproduce-small/encoders/sphere-easy --data data/small --out runs/bench/policy-samplers.json",
}
DIAGNOSTICS_NOTE = (
    "Measured 2026-12-14 on the finished policies of runs/reproduce-small (all three demonstrators)."
)


def reproduce_diagnostics(args: argparse.Namespace) -> dict:
    """The four diagnostic outputs of the 2026-12-14 reproduction side by side, as written."""
    return {
        "commands": DIAGNOSTICS_INPUTS,
        "note": DIAGNOSTICS_NOTE,
        "skill_probe_own_prompts": read_json(args.skill_probe_own),
        "skill_probe_robot_prompts": read_json(args.skill_probe_robot),
        "imagined_pairs": read_json(args.imagined_pairs),
        "samplers": read_json(args.samplers),
    }


# Quoted from each encoder evaluation, in this order; chance_top1 and train are added here.
ENCODER_SMALL_FIGURES = ("ot", "tcc", "frame_centroid", "frame_best", "queries", "clips", "tasks_per_query")
ENCODER_SMALL_NOTES = [
    "The three encoders are the ones `rhyme reproduce --preset small --data data/small --out runs/reproduce-small` "
    "trains and uses (sphere-medium and sphere-hard were trained by the same `rhyme encoder train` command into "
    "that folder). Each stopped at the preset's 28-minute cap on 2 cores shared with other training (2194, 1561 "
    "and 2860 steps of 3000), within the issue's 30 minutes per demonstrator.",
    "Sequence-level OT is the best or tied-best retriever on all three: clearly above TCC everywhere, clearly "
    "above both frame-level scores on sphere-medium (0.39 vs 0.13/0.28), tied with the centroid on sphere-easy "
    "(0.47 vs 0.48) and with both frame-level scores on sphere-hard (0.117, 2.5x chance 0.048). The targets "
    "(0.90, 0.70, OT strictly above on hard) are missed.",
    "The misses are systematic, not scattered (`ot_confusion`: query task -> task of the retrieved clip): on "
    "sphere-easy, robot microwave segments retrieve kettle clips 54 of 58 times, slide cabinet retrieves kettle "
    "73 of 73, kettle retrieves hinge cabinet 45 of 63, while light switch (81/81) and top burner (68/68) are "
    "always right. A policy trained on imagined pairs learns such swaps as if they were correspondences "
    "(docs/RESULTS.md: RHyME-OT's skill transformer maps sphere-easy microwave prompts to the robot's kettle "
    "skill).",
    "What limits it: the t-SNE plots show robot and sphere frames in separate clusters: after 28 minutes of "
    "64-px training the encoder has not aligned the two embodiments; within each embodiment the tasks do "
    "separate. The SwAV term (the one that ties the embodiments together through shared prototypes) sits on its "
    "ln(128) = 4.85 plateau for the first ~600 steps and is still falling steeply at the cap (5.07 -> "
    "3.05-3.76), so these runs are stopped early in the part of training that matters for cross-embodiment "
    "retrieval.",
    "What would fix it: train longer (the `paper` preset's 20000 steps at 112 px on a GPU, or several hours of "
    "`small` on CPU: `rhyme encoder train ... --preset small --steps 20000 --max-minutes 0` resumes these runs); "
    "a SwAV feature queue so equipartition is computed over more than 8 sequences per batch; or the optional OT "
    "task-alignment loss (`task_weight > 0`) that uses the paired snippets.",
]
ENCODER_SMALL_DATA = "rhyme data generate --preset small --out data/small --workers 2"


def clip_label_names(data: str | Path, demonstrator: str) -> list[str]:
    """Each play clip's task set, named as ``rhyme encoder eval``'s OT confusion names them."""
    from rhyme_data.dataset import KitchenDataset
    from training.encoder.evaluate import label_name

    return [label_name(frozenset(ep.tasks)) for ep in KitchenDataset(data).episodes("play", demonstrator)]


def chance_top1(confusion: Mapping[str, Mapping[str, int]], clip_labels: Sequence[str]) -> float:
    """Top-1 accuracy of a retriever that picks a clip at random: over the queries (the OT
    confusion's rows, by query task), the share of clips whose task set is the query's."""
    queries = {task: sum(row.values()) for task, row in confusion.items()}
    hits = sum(n * clip_labels.count(task) / len(clip_labels) for task, n in queries.items())
    return hits / sum(queries.values())


def training_record(run: Path) -> dict:
    """``encoder_report.training_summary`` of an encoder run, with its time cap."""
    sys.path.insert(0, str(HERE))
    from encoder_report import training_summary

    from training.runs import RunDir

    cap = RunDir(run).config_dict().get("max_minutes")
    out: dict = {}
    for key, value in training_summary(run).items():
        out[key] = value
        if key == "train_seconds":  # the cap beside the time it bounds
            out["max_minutes"] = cap
    out.setdefault("max_minutes", cap)
    return out


def encoder_targets(demonstrators: Mapping[str, Mapping]) -> dict:
    """The encoder issue's targets as of 2026-12-14 (OT top-1, 3 digits)."""
    out: dict = {}
    for demo, goal in (("sphere-easy", 0.90), ("sphere-hard", 0.70)):
        if demo in demonstrators:
            ot = demonstrators[demo]["ot"]
            out[f"{demo} ot >= {goal:.2f}"] = {"measured": round(ot, 3), "met": ot >= goal}
    if "sphere-hard" in demonstrators:
        hard = demonstrators["sphere-hard"]
        others = ("tcc", "frame_centroid", "frame_best")
        out["sphere-hard ot above tcc and frame-level"] = {
            "measured": {m: round(hard[m], 3) for m in ("ot", *others)},
            "met": all(hard["ot"] > hard[m] for m in others),
        }
    return out


def encoder_small(args: argparse.Namespace) -> dict:
    """Per ``--run DEMO=RUN``: ``RUN/eval.json`` (its saved encoder evaluation), the chance of a
    random pick, the run's training record; the dataset's counts from ``DATA/card.json``."""
    runs = {demo: Path(run) for demo, run in pairs(args.run).items()}
    demonstrators: dict = {}
    commands: list[str] = []
    files: list[str] = []
    for demo, run in runs.items():
        figures = encoder_figures(run / "eval.json", demo)
        entry = {k: figures[k] for k in ENCODER_SMALL_FIGURES}
        labels = clip_label_names(args.data, demo)
        entry["chance_top1"] = round(chance_top1(figures["ot_confusion"], labels), 4)
        entry["train"] = training_record(run)
        entry["ot_confusion"] = figures["ot_confusion"]
        demonstrators[demo] = entry
        preset = entry["train"].get("preset")
        commands.append(
            f"rhyme encoder train --data {args.data} --demonstrator {demo} --preset {preset} --out {run}"
        )
        commands.append(f"rhyme encoder eval --encoder {run} --data {args.data} --json")
        files += [f"{args.figures}{kind}-{demo}.png" for kind in ("tsne", "ot", "losses")]
        if (run / "losses.png").is_file():  # the t-SNE and OT PNGs are rhyme encoder eval --figures'
            shutil.copyfile(run / "losses.png", f"{args.figures}losses-{demo}.png")
    card = read_json(Path(args.data) / "card.json")
    return {
        "dataset": {"path": str(args.data), "command": ENCODER_SMALL_DATA, "counts": card["counts"]},
        "commands": commands,
        "demonstrators": demonstrators,
        "files": files,
        "targets": encoder_targets(demonstrators),
        "notes": ENCODER_SMALL_NOTES,
    }


# ---------------------------------------------------------------------------------------------
# Command line


def invocation(argv: Sequence[str]) -> str:
    """The command line that wrote a document: this script's repository path and ``argv``
    (absolute paths inside the working directory made relative)."""
    cwd = Path.cwd()

    def relative(arg: str) -> str:
        path = Path(arg)
        if path.is_absolute() and path.is_relative_to(cwd):
            return os.path.relpath(path, cwd)
        return arg

    return shlex.join(["python", SCRIPT, *(relative(a) for a in argv)])


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="what", required=True)

    def command(
        name: str, handler: Callable[[argparse.Namespace], dict], indent: int
    ) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=handler.__doc__.split("\n\n")[0] if handler.__doc__ else None)
        p.set_defaults(handler=handler, indent=indent)
        p.add_argument("--out", type=Path, required=True, help="The JSON file to write.")
        return p

    p = command("whitening-ablation", whitening_ablation, indent=1)
    p.add_argument(
        "--whitened", required=True, help="Run folder of the whitened policies (RUN/eval/DEMO/MODE.json)."
    )
    p.add_argument("--raw", required=True, help="Run folder of the raw-embedding policies, same layout.")
    p.add_argument(
        "--raw-encoder-eval", action="append", help="DEMO=PATH: the raw encoder's saved evaluation."
    )
    p.add_argument(
        "--imagined", help="imagined_pairs.py's scores of the raw run (its rhyme-ot entries are quoted)."
    )
    p.add_argument("--demonstrator", action="append", help="Repeated; default: the three spheres.")
    p.add_argument("--mode", action="append", help="Repeated; default: xskill and rhyme-ot.")
    p.add_argument("--policy-seed", type=int, default=0)

    p = command("encoder-seeds", encoder_seeds, indent=1)
    p.add_argument(
        "--seed0", required=True, help="The whitening ablation's file: encoder seed 0's raw cells."
    )
    p.add_argument("--runs", required=True, help="Folder of enc-DEMO-sS/eval.json and pol-DEMO-sS/MODE.json.")
    p.add_argument("--seeds", default="1", help="Comma-separated encoder seeds besides 0.")
    p.add_argument("--demonstrator", action="append", help="Repeated; default: sphere-easy and sphere-hard.")
    p.add_argument("--policy-seed", type=int, default=0)

    p = command("imagined-ablation", imagined_ablation, indent=2)
    p.add_argument("--data", required=True, help="The dataset whose labels score the imagined prompts.")
    p.add_argument("--demonstrator", required=True)
    p.add_argument("--mode", default="rhyme-ot")
    p.add_argument("--policy-seed", type=int, default=0)
    p.add_argument(
        "--variant", nargs=3, action="append", required=True, metavar=("LABEL", "POLICY", "EVALUATION")
    )

    p = command("imagined-keep", imagined_keep, indent=1)
    p.add_argument("--imagined", required=True, help="imagined_pairs.py --keep's scores.")
    p.add_argument("--demonstrator", required=True)
    p.add_argument("--mode", default="rhyme-ot")
    p.add_argument(
        "--policy", nargs=3, action="append", required=True, metavar=("LABEL", "SEED", "EVALUATION")
    )

    p = command("paired-bound", paired_bound, indent=2)
    p.add_argument("--paired", required=True, help="The fully paired encoder's saved evaluation.")
    p.add_argument("--unpaired", required=True, help="The unpaired encoder's saved evaluation.")
    p.add_argument("--demonstrator", default="sphere-hard")

    p = command("reproduce-diagnostics", reproduce_diagnostics, indent=2)
    for name in ("skill-probe-own", "skill-probe-robot", "imagined-pairs", "samplers"):
        p.add_argument(f"--{name}", required=True, help=f"The {name} output (see the file's commands).")

    p = command("encoder-small", encoder_small, indent=2)
    p.add_argument("--data", required=True)
    p.add_argument("--run", action="append", required=True, help="DEMO=RUN (RUN/eval.json saved), repeated.")
    p.add_argument("--figures", default="docs/results/encoder-small-", help="Path prefix of the PNGs.")
    return parser


def main(argv: Sequence[str] | None = None) -> dict:
    """Write the sub-command's document to ``--out`` and return it."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    document = {**args.handler(args), "command": invocation(argv)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(document, indent=args.indent) + "\n")
    print(f"wrote {args.out}")
    return document


if __name__ == "__main__":
    main()
