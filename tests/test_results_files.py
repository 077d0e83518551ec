"""Every ``docs/results/*.json`` names the command in this repository that wrote it, and
``benchmarks/collect_results.py`` (which writes the files that gather several runs) rebuilds
them from their inputs: checked on small synthetic inputs, and by rebuilding each such file
from inputs taken back out of it with the file's own ``command``."""

from __future__ import annotations

import datetime as dt
import importlib.util
import json
import math
import os
import re
import shlex
import shutil
import statistics
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import typer

REPO = Path(__file__).resolve().parents[1]
RESULTS = sorted((REPO / "docs" / "results").glob("*.json"))
COLLECT = "benchmarks/collect_results.py"
SEPARATORS = {"&&", ";", "||"}
REDIRECTS = {">", ">>", "<"}
SHELL_STEPS = {"cp", "mkdir", "cd"}  # plumbing around a command, not what measured anything
ENV = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


collect = _load(REPO / COLLECT, "collect_results")


# ---------------------------------------------------------------------------------------------
# The command check


def command_parts(command: str) -> list[list[str]]:
    """The simple commands of a shell line (split at ``&&``, ``;``, ``||``), each as its words,
    without redirections or leading ``NAME=value`` assignments."""
    lexer = shlex.shlex(command, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    parts: list[list[str]] = [[]]
    tokens = iter(lexer)
    for token in tokens:
        if token in SEPARATORS:
            parts.append([])
        elif token in REDIRECTS:
            next(tokens, None)  # its target is a file, not an argument
        elif parts[-1] or not ENV.match(token):
            parts[-1].append(token)
    return [p for p in parts if p]


def _options(words: list[str]) -> list[str]:
    return [w.split("=", 1)[0] for w in words if w.startswith("--")]


def check_cli(app: typer.Typer, words: list[str]) -> None:
    """``words`` name a command of ``app`` (its groups, then the command) and only its options."""
    command = typer.main.get_command(app)
    path = []
    while hasattr(command, "commands"):  # a group (typer vendors its own click)
        assert words and not words[0].startswith("-"), f"no sub-command after {path or 'the program'}"
        name, words = words[0], words[1:]
        path.append(name)
        command = command.commands.get(name)
        assert command is not None, f"no command {' '.join(path)!r}"
    known = {o for p in command.params for o in (*p.opts, *p.secondary_opts)} | {"--help"}
    unknown = [o for o in _options(words) if o not in known]
    assert not unknown, f"{' '.join(path)}: no option {unknown}"


def check_script(words: list[str]) -> None:
    """``python benchmarks/X.py ...``: the script exists and takes these options (its own
    parser where it exposes ``build_parser``, else the option strings it declares)."""
    assert len(words) > 1 and re.fullmatch(r"benchmarks/[\w-]+\.py", words[1]), f"not a benchmark: {words}"
    script = REPO / words[1]
    assert script.is_file(), f"{words[1]} does not exist"
    source = script.read_text()
    if "def build_parser" in source:
        parser = _load(script, script.stem).build_parser()
        try:
            parser.parse_args(words[2:])
        except SystemExit as exc:  # argparse's way to refuse
            raise AssertionError(f"{words[1]} refuses {words[2:]}") from exc
        return
    for option in _options(words[2:]):
        names = {option, "--" + option.removeprefix("--no-")}  # BooleanOptionalAction's --no-X
        assert any(f'"{n}"' in source or f"'{n}'" in source for n in names), f"{words[1]}: no option {option}"


def check_command(command: str) -> None:
    """Every part of a shell line runs a program of this repository (or is plumbing)."""
    import client.cli
    import rhyme_cli

    parts = command_parts(command)
    assert parts, "an empty command"
    for words in parts:
        program = words[0]
        if program in ("rhyme", ".venv/bin/rhyme"):
            check_cli(rhyme_cli.app, words[1:])
        elif program in ("rhyme-client", ".venv/bin/rhyme-client"):
            check_cli(client.cli.app, words[1:])
        elif program in ("python", "python3", ".venv/bin/python"):
            check_script(words)
        elif program == "git":
            assert words[1:2] == ["clone"], f"git {words[1:2]}: only git clone sets a run up"
        else:
            assert program in SHELL_STEPS, f"{program!r} is no program of this repository"


@pytest.mark.parametrize("path", RESULTS, ids=[p.name for p in RESULTS])
def test_each_results_file_names_the_command_that_wrote_it(path: Path) -> None:
    document = json.loads(path.read_text())
    assert isinstance(document.get("command"), str), f"{path.name}: no top-level 'command'"
    check_command(document["command"])


@pytest.mark.parametrize(
    "command",
    [
        "rhyme policy nosuch --out x.json",
        "rhyme reproduce --out runs/x --no-such-option",
        "rhyme",
        "python benchmarks/nosuch.py --out x.json",
        "python benchmarks/bench_scale.py --no-such-flag 1",
        f"python {COLLECT} whitening-ablation --out x.json",  # its required inputs are missing
        "rhyme data generate --preset small --out d && rm -rf runs",
        "git push origin main",
        "python /tmp/anything.py",
    ],
)
def test_the_check_refuses_what_no_program_here_writes(command: str) -> None:
    with pytest.raises(AssertionError):
        check_command(command)


def test_the_check_accepts_chains_redirections_and_plumbing() -> None:
    check_command(
        "MUJOCO_GL=egl rhyme encoder eval --encoder runs/e --data d --json > runs/e/eval.json && "
        "mkdir -p out; cd . && .venv/bin/python benchmarks/imagined_pairs.py --run r --data d --out o.json "
        "&& cp o.json docs/results/o.json"
    )
    assert command_parts("a 'b c' > f && d") == [["a", "b c"], ["d"]]


# ---------------------------------------------------------------------------------------------
# Synthetic inputs

TASKS = ("microwave", "kettle", "light switch", "slide cabinet", "bottom burner", "top burner")
COMPOSITIONS = (TASKS[:4], TASKS[2:])


def make_trials(rng: np.random.Generator, n: int, steps: tuple[int, ...] = (10000, 11000)) -> list[dict]:
    """``n`` trials as ``rhyme policy eval`` records them, with random outcomes."""
    trials = []
    for i in range(n):
        prompted = list(COMPOSITIONS[i % 2])
        completed = [t for t in TASKS if rng.random() < 0.5]
        attempted = sorted(set(completed) | {t for t in TASKS if rng.random() < 0.2})
        trials.append(
            {
                "prompted": prompted,
                "completed": completed,
                "attempted": attempted,
                "recall": len(set(prompted) & set(completed)) / len(prompted),
                "imprecision": len(set(attempted) - set(prompted)) / len(attempted) if attempted else 0.0,
                "checkpoint_step": steps[i % len(steps)],
            }
        )
    return trials


def write_evaluation(path: Path, trials: list[dict], demonstrator: str = "sphere-easy") -> Path:
    """An evaluation file of ``trials`` (its own summary as ``rhyme policy eval`` writes it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    document = {
        "task_recall": statistics.mean(t["recall"] for t in trials),
        "task_imprecision": statistics.mean(t["imprecision"] for t in trials),
        "trials": len(trials),
        "diagnostics": {},  # every figure the gathered files quote comes from the trials
        "demonstrator": demonstrator,
        "per_trial": trials,
    }
    path.write_text(json.dumps(document))
    return path


def expected_cell(trials: list[dict]) -> dict:
    """What a gathered file should quote of an evaluation of ``trials``, computed independently."""
    recalls = [t["recall"] for t in trials]
    return {
        "task_recall": statistics.mean(recalls),
        "task_recall_stderr": statistics.stdev(recalls) / math.sqrt(len(recalls)),
        "task_imprecision": statistics.mean(t["imprecision"] for t in trials),
        "tasks_completed_per_trial": statistics.mean(len(t["completed"]) for t in trials),
        "first_task_attempted": statistics.mean(t["prompted"][0] in t["attempted"] for t in trials),
        "last_step": max(t["checkpoint_step"] for t in trials),
    }


def run_collect(argv: list[str]) -> dict:
    """The sub-command's document, checked to be what its own ``command`` writes again."""
    document = collect.main(argv)
    out = Path(argv[argv.index("--out") + 1])
    assert json.loads(out.read_text()) == document
    assert document["command"] == shlex.join(["python", COLLECT, *argv])
    again = collect.main(shlex.split(document["command"])[2:])
    assert again == document
    return document


def test_prompt_specific_recall_is_recall_minus_the_recall_against_the_other_compositions() -> None:
    a, b = ["w", "x"], ["x", "y"]
    trials = [
        {"prompted": a, "completed": ["w", "x"], "attempted": ["w", "x"], "recall": 1.0},  # against b: 0.5
        {"prompted": b, "completed": ["y"], "attempted": ["y", "w"], "recall": 0.5},  # against a: 0.0
    ]
    figures = collect.trial_figures(trials)
    assert figures["prompt_specific_recall"] == pytest.approx(0.75 - 0.25)
    assert figures["first_task_attempted"] == 0.5 and figures["tasks_completed_per_trial"] == 1.5
    assert figures["task_recall_stderr"] == pytest.approx(statistics.stdev([1.0, 0.5]) / math.sqrt(2))
    assert collect.trial_figures(trials[:1])["prompt_specific_recall"] is None  # one composition


def test_whitening_ablation_quotes_each_evaluations_means(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    rng = np.random.default_rng(0)
    made = {}
    for run in ("white", "raw"):
        for demo in ("sphere-easy", "sphere-hard"):
            for mode in ("xskill", "rhyme-ot"):
                made[run, demo, mode] = make_trials(rng, 40)
                write_evaluation(Path(f"{run}/eval/{demo}/{mode}.json"), made[run, demo, mode], demo)
    Path("enc.json").write_text(json.dumps({"sphere-easy": {"centroid_cosine": 0.36249}}))
    argv = ["whitening-ablation", "--whitened", "white", "--raw", "raw", "--demonstrator", "sphere-easy"]
    argv += [
        "--demonstrator",
        "sphere-hard",
        "--raw-encoder-eval",
        "sphere-easy=enc.json",
        "--out",
        "o/w.json",
    ]
    doc = run_collect(argv)
    assert doc["trials"] == 40 and doc["policy_seed"] == 0
    assert doc["mean_embedding_cosine_robot_vs_play_raw"] == {"sphere-easy": 0.362}
    for (run, demo, mode), trials in made.items():
        got = doc["cells"][demo][mode]["whitened" if run == "white" else "raw"]
        for name, value in expected_cell(trials).items():
            assert got[name] == pytest.approx(value, abs=5e-5), (run, demo, mode, name)
        assert got["evaluation"] == f"{run}/eval/{demo}/{mode}.json"


def test_encoder_seeds_take_seed_0_from_the_ablation_and_every_other_seed_from_its_runs(
    tmp_path, monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)
    rng = np.random.default_rng(1)
    raw = {"task_recall": 0.1, "evaluation": "raw.json"}
    ablation = {
        "trials": 20,
        "cells": {"sphere-easy": {"xskill": {"raw": raw}, "rhyme-ot": {"raw": {**raw, "task_recall": 0.6}}}},
        "mean_embedding_cosine_robot_vs_play_raw": {"sphere-easy": 0.36},
    }
    Path("ablation.json").write_text(json.dumps(ablation))
    made = {mode: make_trials(rng, 20) for mode in ("xskill", "rhyme-ot")}
    for mode, trials in made.items():
        write_evaluation(Path(f"seeds/pol-sphere-easy-s1/{mode}.json"), trials)
    encoder = {"centroid_cosine": 0.549612, "ot": 0.80583, "tcc": 0.3, "knn_purity": 0.99861, "extra": 1}
    Path("seeds/enc-sphere-easy-s1").mkdir(parents=True)
    Path("seeds/enc-sphere-easy-s1/eval.json").write_text(json.dumps({"sphere-easy": encoder}))
    argv = ["encoder-seeds", "--seed0", "ablation.json", "--runs", "seeds", "--demonstrator", "sphere-easy"]
    doc = run_collect([*argv, "--out", "s.json"])["encoder_seeds"]["sphere-easy"]
    assert doc["0"]["gap_rhyme_ot_minus_xskill"] == 0.5 and doc["0"]["centroid_cosine"] == 0.36
    seed1 = doc["1"]
    assert seed1["centroid_cosine"] == 0.5496 and seed1["ot"] == 0.8058 and seed1["knn_purity"] == 0.9986
    assert seed1["frame_centroid"] is None and "extra" not in seed1  # what the evaluation lacks stays unsaid
    gap = statistics.mean(t["recall"] for t in made["rhyme-ot"]) - statistics.mean(
        t["recall"] for t in made["xskill"]
    )
    assert seed1["gap_rhyme_ot_minus_xskill"] == pytest.approx(gap, abs=5e-5)


def test_imagined_ablation_scores_each_variants_imagined_prompts(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    # Two robot episodes of two tasks; clips c0..c2 show one task each.
    robot = {"ep0": [("a", 0, 10), ("b", 10, 20)], "ep1": [("a", 0, 5), ("c", 5, 20)]}
    clips = {"c0": {"a"}, "c1": {"b"}, "c2": {"c"}}
    monkeypatch.setattr(collect, "dataset_labels", lambda data, demo: (robot, clips))
    answers = {  # ep0: both segments right (complete); ep1: its second segment shows b, not c
        "ep0": {
            "segments": [{"start": 0, "end": 10, "clip_id": "c0"}, {"start": 10, "end": 20, "clip_id": "c1"}]
        },
        "ep1": {
            "segments": [{"start": 0, "end": 5, "clip_id": "c0"}, {"start": 5, "end": 20, "clip_id": "c1"}]
        },
    }
    Path("ot/prompts").mkdir(parents=True)
    Path("ot/prompts/imagined-ot.json").write_text(json.dumps(answers))
    Path("oracle").mkdir()
    rng = np.random.default_rng(2)
    for name in ("ot", "oracle"):
        write_evaluation(Path(f"{name}.json"), make_trials(rng, 10), "sphere-medium")
    argv = ["imagined-ablation", "--data", "d", "--demonstrator", "sphere-medium"]
    argv += ["--variant", "OT, 4 segments", "ot", "ot.json", "--variant", "oracle", "oracle", "oracle.json"]
    doc = run_collect([*argv, "--out", "a.json"])
    ot, oracle = doc["variants"]["OT, 4 segments"], doc["variants"]["oracle"]
    assert (ot["segment_hit_rate"], ot["episodes_complete"], ot["chop_bound"]) == (0.75, 0.5, 1.0)
    assert "segment_hit_rate" not in oracle and oracle["policy"] == "oracle"
    assert ot["task_recall"] == pytest.approx(
        statistics.mean(t["recall"] for t in json.loads(Path("ot.json").read_text())["per_trial"])
    )


def test_imagined_keep_regroups_the_scores_and_quotes_each_seed(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    scores = {"segments": 10, "task_hit_rate": 0.612345, "keep_0.25": {"segments": 3, "task_hit_rate": 0.8}}
    Path("keep.json").write_text(json.dumps({"sphere-easy": {"rhyme-ot": scores}}))
    rng = np.random.default_rng(3)
    trials = make_trials(rng, 30)
    write_evaluation(Path("s0.json"), trials)
    argv = ["imagined-keep", "--imagined", "keep.json", "--demonstrator", "sphere-easy"]
    doc = run_collect([*argv, "--policy", "keep 1", "0", "s0.json", "--out", "k.json"])
    assert doc["imagined"]["sphere-easy"]["rhyme-ot"] == {
        "all": {"segments": 10, "task_hit_rate": 0.6123},
        "keep_0.25": {"segments": 3, "task_hit_rate": 0.8},
    }
    seed = doc["policies"]["keep 1"]["seed 0"]
    assert seed["task_recall"] == round(statistics.mean(t["recall"] for t in trials), 4)
    assert seed["evaluation"] == "s0.json" and doc["trials"] == 30


def test_paired_bound_quotes_both_evaluations_and_the_day_they_were_made(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    for name, ot in (("p.json", 0.52), ("u.json", 0.36)):
        Path(name).write_text(json.dumps({"sphere-hard": {"ot": ot, "queries": 838}}))
        day = dt.datetime(2026, 12, 19, 12, tzinfo=dt.UTC).timestamp()
        os.utime(name, (day, day))
    doc = run_collect(["paired-bound", "--paired", "p.json", "--unpaired", "u.json", "--out", "b.json"])
    assert doc["measured"] == "2026-12-19"
    assert doc["paired"]["ot"] == 0.52 and doc["unpaired"]["ot"] == 0.36
    assert doc["paired"]["queries"] == 838 and "command" in doc["paired"]


def test_chance_top1_is_the_share_of_clips_a_random_pick_gets_right() -> None:
    confusion = {"a": {"a": 3, "b": 1}, "b": {"a": 4}}  # 4 queries of a, 4 of b
    assert collect.chance_top1(confusion, ["a", "b", "b", "b"]) == pytest.approx((4 * 0.25 + 4 * 0.75) / 8)


def test_encoder_small_gathers_each_runs_evaluation_training_and_targets(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(collect, "clip_label_names", lambda data, demo: ["a", "a", "b", "c"])
    Path("data").mkdir()
    Path("data/card.json").write_text(json.dumps({"counts": {"robot": {"episodes": 2}}}))
    run = Path("enc")
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"preset": "small", "steps": 3000, "max_minutes": 28.0}))
    rows = [{"step": 1, "elapsed_s": 1.0, "loss": 5.3449, "swav": 5.0, "tcn": 2.8}]
    rows.append({"step": 2860, "elapsed_s": 1680.1, "loss": 1.7891, "swav": 3.1, "tcn": 0.24})
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (run / "losses.png").write_bytes(b"png")
    figures = dict(
        ot=0.95, tcc=0.1, frame_centroid=0.2, frame_best=0.3, queries=4, clips=4, tasks_per_query=1
    )
    (run / "eval.json").write_text(json.dumps({"sphere-easy": {**figures, "ot_confusion": {"a": {"a": 4}}}}))
    argv = ["encoder-small", "--data", "data", "--run", "sphere-easy=enc", "--figures", "figs/e-"]
    Path("figs").mkdir()
    doc = run_collect([*argv, "--out", "e.json"])
    entry = doc["demonstrators"]["sphere-easy"]
    assert entry["chance_top1"] == 0.5 and entry["ot"] == 0.95
    assert entry["train"] == {
        "preset": "small",
        "steps": 2860,
        "of_steps": 3000,
        "train_seconds": 1680.1,
        "max_minutes": 28.0,
        "first_losses": {"loss": 5.345, "swav": 5.0, "tcn": 2.8},
        "final_losses": {"loss": 1.789, "swav": 3.1, "tcn": 0.24},
    }
    assert doc["targets"] == {"sphere-easy ot >= 0.90": {"measured": 0.95, "met": True}}
    assert doc["dataset"]["counts"] == {"robot": {"episodes": 2}}
    assert doc["commands"][1] == "rhyme encoder eval --encoder enc --data data --json"
    assert Path("figs/e-losses-sphere-easy.png").read_bytes() == b"png"


# ---------------------------------------------------------------------------------------------
# The committed files, rebuilt by their own command from inputs taken back out of them


def collect_words(document: dict) -> list[str]:
    """The ``collect_results.py`` part of a file's command, as its argv."""
    for words in command_parts(document["command"]):
        if words[:2] == ["python", COLLECT]:
            return words[2:]
    raise AssertionError(f"no {COLLECT} in {document['command']!r}")


def option_values(words: list[str], option: str) -> list[str]:
    return [words[i + 1] for i, w in enumerate(words) if w == option]


def write_json(path: str | Path, document: object) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(document))


def evaluation_of(entry: dict, demonstrator: str, trials: int) -> dict:
    """An evaluation without per-trial records whose quoted figures are ``entry``'s."""
    figures = {k: v for k, v in entry.items() if k not in ("evaluation", "policy", "last_step")}
    out = {
        "task_recall": figures.pop("task_recall"),
        "task_imprecision": figures.pop("task_imprecision"),
        "trials": trials,
        "diagnostics": figures,
        "demonstrator": demonstrator,
    }
    if entry.get("last_step") is not None:
        out["checkpoints"] = [f"step_{entry['last_step']:06d}.pt"]
    return out


def cells(document: dict) -> Iterator[tuple[str, dict]]:
    """(demonstrator, cell) of a whitening ablation or encoder-seed file."""
    for demo, by_mode in document.get("cells", {}).items():
        for by_variant in by_mode.values():
            yield from ((demo, c) for c in by_variant.values())
    for demo, by_seed in document.get("encoder_seeds", {}).items():
        for entry in by_seed.values():
            yield from ((demo, entry[m]) for m in ("xskill", "rhyme-ot"))


def inputs_whitening(doc: dict, words: list[str], monkeypatch) -> None:
    for demo, entry in cells(doc):
        write_json(entry["evaluation"], evaluation_of(entry, demo, doc["trials"]))
    for demo, path in collect.pairs(option_values(words, "--raw-encoder-eval")).items():
        write_json(path, {demo: {"centroid_cosine": doc["mean_embedding_cosine_robot_vs_play_raw"][demo]}})


def inputs_encoder_seeds(doc: dict, words: list[str], monkeypatch) -> None:
    seed0 = option_values(words, "--seed0")[0]
    Path(seed0).parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(REPO / seed0, seed0)
    runs = option_values(words, "--runs")[0]
    for demo, by_seed in doc["encoder_seeds"].items():
        for seed, entry in by_seed.items():
            for mode in ("xskill", "rhyme-ot"):
                write_json(entry[mode]["evaluation"], evaluation_of(entry[mode], demo, doc["trials"]))
            if seed != "0":
                figures = {k: entry[k] for k in collect.ENCODER_FIGURES}
                write_json(f"{runs}/enc-{demo}-s{seed}/eval.json", {demo: figures})


def inputs_imagined_ablation(doc: dict, words: list[str], monkeypatch) -> None:
    names = ("segment_hit_rate", "episodes_complete", "chop_bound")
    scores = {
        v["policy"]: {"task_hit_rate": v[names[0]], **{k: v[k] for k in names[1:]}} if names[0] in v else None
        for v in doc["variants"].values()
    }
    monkeypatch.setattr(collect, "imagined_scores", lambda policy, labels: scores[policy])
    for entry in doc["variants"].values():
        write_json(entry["evaluation"], evaluation_of(entry, doc["demonstrator"], doc["trials"]))


def inputs_imagined_keep(doc: dict, words: list[str], monkeypatch) -> None:
    flat = {
        demo: {
            mode: {**s["all"], **{k: v for k, v in s.items() if k != "all"}} for mode, s in by_mode.items()
        }
        for demo, by_mode in doc["imagined"].items()
    }
    write_json(option_values(words, "--imagined")[0], flat)
    for by_seed in doc["policies"].values():
        for entry in by_seed.values():
            write_json(entry["evaluation"], evaluation_of(entry, doc["demonstrator"], doc["trials"]))


def inputs_paired_bound(doc: dict, words: list[str], monkeypatch) -> None:
    day = dt.datetime.fromisoformat(doc["measured"]).replace(hour=12, tzinfo=dt.UTC).timestamp()
    demo = option_values(words, "--demonstrator")[0]
    for name in ("paired", "unpaired"):
        path = option_values(words, f"--{name}")[0]
        write_json(path, {demo: {k: v for k, v in doc[name].items() if k != "command"}})
        os.utime(path, (day, day))


def inputs_diagnostics(doc: dict, words: list[str], monkeypatch) -> None:
    for option, key in (
        ("--skill-probe-own", "skill_probe_own_prompts"),
        ("--skill-probe-robot", "skill_probe_robot_prompts"),
        ("--imagined-pairs", "imagined_pairs"),
        ("--samplers", "samplers"),
    ):
        write_json(option_values(words, option)[0], doc[key])


def inputs_encoder_small(doc: dict, words: list[str], monkeypatch) -> None:
    data = option_values(words, "--data")[0]
    write_json(f"{data}/card.json", {"counts": doc["dataset"]["counts"]})
    chances = {json.dumps(e["ot_confusion"]): e["chance_top1"] for e in doc["demonstrators"].values()}
    monkeypatch.setattr(collect, "clip_label_names", lambda data, demo: [])
    monkeypatch.setattr(collect, "chance_top1", lambda confusion, labels: chances[json.dumps(confusion)])
    Path(option_values(words, "--figures")[0]).parent.mkdir(parents=True, exist_ok=True)
    for demo, run in collect.pairs(option_values(words, "--run")).items():
        entry = doc["demonstrators"][demo]
        figures = {k: v for k, v in entry.items() if k not in ("chance_top1", "train")}
        write_json(f"{run}/eval.json", {demo: figures})
        train = entry["train"]
        config = {"preset": train["preset"], "steps": train["of_steps"], "max_minutes": train["max_minutes"]}
        write_json(f"{run}/config.json", config)
        rows = [{"step": 1, "elapsed_s": 1.0, **train["first_losses"]}]
        rows.append({"step": train["steps"], "elapsed_s": train["train_seconds"], **train["final_losses"]})
        Path(run, "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


REBUILT = {
    "whitening-ablation.json": inputs_whitening,
    "encoder-seeds-raw.json": inputs_encoder_seeds,
    "imagined-ablation.json": inputs_imagined_ablation,
    "imagined-keep.json": inputs_imagined_keep,
    "encoder-hard-paired-bound.json": inputs_paired_bound,
    "reproduce-small-diagnostics-2026-12-14.json": inputs_diagnostics,
    "encoder-small-2026-12-14.json": inputs_encoder_small,
}


@pytest.mark.parametrize("name", sorted(REBUILT))
def test_a_gathered_file_is_what_its_own_command_writes(name: str, tmp_path, monkeypatch) -> None:
    """Same keys and numbers, and the command the file names: the file is in the script's schema.

    Where an input is an encoder evaluation, which ``rhyme encoder eval --json`` prints, the
    file's command first saves it (``... > RUN/eval.json &&``); the script's own command is the
    rest of the line."""
    committed = json.loads((REPO / "docs" / "results" / name).read_text())
    words = collect_words(committed)
    assert option_values(words, "--out") == [f"docs/results/{name}"]
    monkeypatch.chdir(tmp_path)
    REBUILT[name](committed, words, monkeypatch)
    rebuilt = collect.main(words)
    assert committed["command"] in (
        rebuilt["command"],
        *[p + rebuilt["command"] for p in _prefixes(committed)],
    )
    assert {k: v for k, v in rebuilt.items() if k != "command"} == {
        k: v for k, v in committed.items() if k != "command"
    }


def _prefixes(document: dict) -> list[str]:
    """The steps before the script in a file's command (``"A && B && "``), if any."""
    head, sep, _ = document["command"].rpartition(f" && python {COLLECT} ")
    return [head + " && "] if sep else []
