"""A reproduction's results on disk: where each evaluation lives, every evaluation pooled
into one cell per demonstrator and mode, the prompt design, and ``RUN/results.json``.

    RUN/eval/<demo>/<mode>[-s<seed>][-robot].json   one evaluation (``eval_path``)
    RUN/commands.txt                                every invocation's command line
    RUN/results.json, RUN/REPORT.md, RUN/results.png

``results.json`` holds, at top level, the ``command`` that wrote the run, the ``holdout``
compositions, ``prompts_per_composition`` and the prompt set's ``blind_ceiling``; per
demonstrator and mode a cell (``training.evaluation.summary.pool_seeds``) with its
per-trial records; the robot-prompt cells; ``task_steering`` per demonstrator, mode and task (how far the video
moves each task, ``training.evaluation.prompting.task_steering``); and the claims
(``training.claims``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from sim.constants import SPHERE_DEMONSTRATORS
from training.modes import MODES

DEMONSTRATORS = SPHERE_DEMONSTRATORS  # the demonstrators a reproduction trains for


def policy_dir(run: Path, demo: str, mode: str, seed: int = 0) -> Path:
    return run / "policies" / demo / (mode if seed == 0 else f"{mode}-s{seed}")


def eval_path(run: Path, demo: str, mode: str, seed: int = 0, prompts_of: str | None = None) -> Path:
    seed_part = "" if seed == 0 else f"-s{seed}"
    prompts_part = "" if prompts_of in (None, demo) else f"-{prompts_of}"
    return run / "eval" / demo / f"{mode}{seed_part}{prompts_part}.json"


# eval_path's file names: <mode>[-s<seed>][-robot].json
EVAL_NAME = re.compile(r"^(?P<mode>.+?)(?:-s(?P<seed>\d+))?(?P<robot>-robot)?$")


def collect_evaluations(run: Path) -> tuple[dict, dict]:
    """``(results, robot_results)``: every evaluation in ``RUN/eval/``, this invocation's and
    earlier ones' (over other demonstrators, modes or seeds), one cell per demonstrator and
    mode pooling its seeds (``pool_seeds``), in the canonical orders."""
    from training.evaluation.summary import pool_seeds

    found: dict[tuple[str, str, str], dict[int, dict]] = {}
    for path in sorted((run / "eval").glob("*/*.json")):
        name = EVAL_NAME.match(path.stem)
        if name is None or name["mode"] not in MODES:
            continue
        table = "robot" if name["robot"] else "demo"
        cell = found.setdefault((table, path.parent.name, name["mode"]), {})
        cell[int(name["seed"] or 0)] = json.loads(path.read_text())
    tables: dict[str, dict] = {"demo": {}, "robot": {}}
    demo_rank = {d: i for i, d in enumerate(DEMONSTRATORS)}
    for table, demo, mode in sorted(
        found, key=lambda k: (k[0], demo_rank.get(k[1], len(demo_rank)), k[1], _mode_rank(k[2]))
    ):
        tables[table].setdefault(demo, {})[mode] = pool_seeds(found[table, demo, mode])
    return tables["demo"], tables["robot"]


def _mode_rank(mode: str) -> int:
    return MODES.index(mode) if mode in MODES else len(MODES)


COMMANDS = "commands.txt"


def record_command(run: Path, command: str | None) -> None:
    """Append an invocation's command line to ``RUN/commands.txt`` (once per distinct line)."""
    if not command:
        return
    path = run / COMMANDS
    known = path.read_text().splitlines() if path.is_file() else []
    if command not in known:
        with path.open("a") as fh:
            fh.write(command + "\n")


def run_command(run: Path) -> str | None:
    """The commands that wrote a run, in order, joined by " && " (results.json's ``command``)."""
    path = run / COMMANDS
    lines = [line for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []
    return " && ".join(lines) or None


def prompt_design(results: dict) -> dict:
    """``holdout`` (the compositions in prompt order), ``prompts_per_composition``, the prompt
    set's ``blind_ceiling`` and ``perfect_following`` (the figures of a policy doing exactly
    each prompt: the scale of prompt-specific recall), from the first cell's records (every
    demonstrator's prompts show the same compositions in the same order)."""
    from training.evaluation.prompting import (
        blind_ceiling,
        perfect_following,
        prompt_set,
        prompts_per_composition,
    )

    cells = [c for per_mode in results.values() for c in per_mode.values() if c.get("per_trial")]
    if not cells:
        return {}
    prompts = prompt_set(cells[0]["per_trial"])
    holdout = list(dict.fromkeys(tuple(p) for p in prompts))
    return {
        "holdout": [list(c) for c in holdout],
        "prompts_per_composition": prompts_per_composition(prompts),
        "blind_ceiling": blind_ceiling(prompts),
        "perfect_following": perfect_following(prompts),
    }


def steering_by_cell(results: dict) -> dict:
    """``{demo: {mode: task_steering(...)}}`` over each cell's trials (``prompting.task_steering``)."""
    from training.evaluation.prompting import task_steering

    return {
        demo: {
            mode: task_steering(cell["per_trial"]) for mode, cell in per_mode.items() if cell.get("per_trial")
        }
        for demo, per_mode in results.items()
    }


def write_results(run: Path, preset: str, config: dict, timing: dict) -> dict:
    """``RUN/results.json`` (and REPORT.md, results.png) from every evaluation in ``RUN/eval``."""
    from training.claims import check_targets
    from training.report import write_report

    results, robot_results = collect_evaluations(run)
    document = {
        "command": run_command(run),
        "preset": preset,
        **prompt_design(results),
        "results": results,
        "robot_prompts": robot_results,
        "task_steering": steering_by_cell(results),
        "targets": check_targets(results, robot_results),
        "config": config,
        "wall_time_s": timing["wall_time_s"],
        "wall_time_s_after_data": round(timing["wall_time_s"] - timing["stage_seconds"].get("data", 0.0), 1),
        **timing,
    }
    (run / "results.json").write_text(json.dumps(document, indent=2) + "\n")
    write_report(document, run / "REPORT.md", run / "results.png")
    return document
