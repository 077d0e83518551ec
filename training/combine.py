"""One report from reproductions that each ran some of the demonstrators.

A dataset can hold the robot and a single demonstrator (``rhyme data generate
--demonstrator``), so the three demonstrators of a reproduction may be generated, trained
and evaluated as three runs, on three machines or in three sittings. ``combine`` writes the
report the single run would have written::

    OUT/eval/<demo>/*.json      each source run's evaluations (copied, so OUT stands alone)
    OUT/sources.json            {demo: {"run": RUN, "data": DATASET}}
    OUT/reproduce.json          the runs' common config, demonstrators joined
    OUT/commands.txt            every source run's commands, then the combining one
    OUT/results.json, REPORT.md, results.png   as ``rhyme reproduce`` writes them

It refuses runs that are not the same experiment: their configs must agree in everything but
the demonstrators and the process counts, each demonstrator must come from one run only, and
their datasets must hold the same robot episodes and eval prompts (same generator version,
seed, holdout and preset but for the demonstrators; each demonstrator draws from its own
random streams, so a single-demonstrator dataset holds exactly the full preset's robot
episodes). Wall time is the sum of the runs' wall times, stage seconds are kept per stage
(the ``data`` stage summed).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from training.results import DEMONSTRATORS, record_command, write_results
from training.stage_times import recorded_times

# ReproduceConfig fields that say how many processes ran, not what was run.
RESOURCE_FIELDS = frozenset({"workers", "eval_workers", "policy_jobs"})
# Dataset-card fields that may differ between the datasets of one experiment.
CARD_FREE_FIELDS = frozenset({"demonstrators", "eval_demonstrators", "generated_seconds", "counts"})


class CombineError(ValueError):
    """Runs that cannot be reported together; the message names the run and the difference."""


def _run_config(run: Path) -> dict:
    path = run / "reproduce.json"
    if not path.is_file():
        raise CombineError(f"{run} is not a reproduction run (no reproduce.json)")
    return json.loads(path.read_text())


def _run_demonstrators(run: Path) -> list[str]:
    found = sorted(p.name for p in (run / "eval").glob("*") if p.is_dir() and any(p.glob("*.json")))
    if not found:
        raise CombineError(f"{run} holds no evaluations (RUN/eval/<demo>/<mode>.json)")
    return found


def _run_data(run: Path) -> Path:
    path = run / "manifest.json"
    data = json.loads(path.read_text()).get("data") if path.is_file() else None
    if not data:
        raise CombineError(f"{run} has no manifest.json naming its dataset")
    return Path(data) if Path(data).is_absolute() or Path(data).exists() else run / data


def dataset_identity(card: dict) -> dict:
    """The dataset card without the fields that name its demonstrators: equal for datasets
    that hold the same robot episodes and eval prompts."""
    same = {k: v for k, v in card.items() if k not in CARD_FREE_FIELDS}
    same["preset"] = {k: v for k, v in card.get("preset", {}).items() if k != "demonstrators"}
    counts = card.get("counts", {})
    same["robot_counts"] = [counts.get("robot"), counts.get("eval", {}).get("robot")]
    return same


def _check_same(what: str, first: tuple[Path, dict], other: tuple[Path, dict]) -> None:
    differ = sorted(k for k in first[1].keys() | other[1].keys() if first[1].get(k) != other[1].get(k))
    if differ:
        raise CombineError(
            f"{other[0]} and {first[0]} differ in their {what} ({', '.join(differ)}): "
            "they are not one experiment"
        )


def combine(runs: list[Path], out: Path, command: str | None = None) -> dict:
    """Write ``out``'s report from ``runs`` (see the module docstring); returns results.json."""
    from rhyme_data.dataset import CARD

    if len(runs) < 2:
        raise CombineError("give at least two runs to combine")
    configs, cards, sources = [], [], {}
    for run in runs:
        cfg = _run_config(run)
        configs.append((run, {k: v for k, v in cfg.items() if k not in RESOURCE_FIELDS | {"demonstrators"}}))
        data = _run_data(run)
        if not (data / CARD).is_file():
            raise CombineError(f"{run}'s dataset {data} has no {CARD}")
        cards.append((run, dataset_identity(json.loads((data / CARD).read_text()))))
        for demo in _run_demonstrators(run):
            if demo in sources:
                raise CombineError(f"{demo} is evaluated in both {sources[demo]['run']} and {run}")
            sources[demo] = {"run": str(run), "data": str(data)}
    for other in configs[1:]:
        _check_same("configs", configs[0], other)
    for other in cards[1:]:
        _check_same("datasets", cards[0], other)
    if out.resolve() in {r.resolve() for r in runs}:
        raise CombineError(f"--out {out} is one of the runs: give a new folder")

    out.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(out / "eval", ignore_errors=True)  # a rerun reflects the runs as they are now
    (out / "commands.txt").unlink(missing_ok=True)
    stages: dict[str, float] = {}
    invocations: list[float] = []
    for run in runs:
        for line in (
            (run / "commands.txt").read_text().splitlines() if (run / "commands.txt").is_file() else []
        ):
            record_command(out, line)
        run_stages, run_invocations = recorded_times(run / "timings.json")
        for name, seconds in run_stages.items():
            stages[name] = round(stages.get(name, 0.0) + seconds, 2)
        invocations += run_invocations
    record_command(out, command)
    for demo, source in sources.items():
        shutil.copytree(Path(source["run"]) / "eval" / demo, out / "eval" / demo)
    order = {d: i for i, d in enumerate(DEMONSTRATORS)}
    config = {
        **json.loads((runs[0] / "reproduce.json").read_text()),
        "demonstrators": sorted(sources, key=lambda d: order.get(d, len(order))),
    }
    (out / "reproduce.json").write_text(json.dumps(config, indent=2) + "\n")
    (out / "sources.json").write_text(json.dumps(sources, indent=2) + "\n")
    timing = {
        "wall_time_s": round(sum(invocations), 2),
        "stage_seconds": stages,
        "invocations": len(invocations),
    }
    return write_results(out, config["preset"], config, timing)
