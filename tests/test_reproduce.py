"""``rhyme reproduce --preset tiny``: every stage really runs, writes its outputs, and resumes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from training.policy.config import MODES
from training.reproduce import DEMONSTRATORS
from training.runs import RunDir

pytestmark = pytest.mark.slow  # a real server process or the whole pipeline (fast lane: -m 'not slow')


def test_tiny_pipeline_writes_results_manifest_and_report(tiny_reproduction):
    run = tiny_reproduction
    doc = json.loads((run / "results.json").read_text())
    assert set(doc["results"]) == set(DEMONSTRATORS)
    for demo in DEMONSTRATORS:
        assert set(doc["results"][demo]) == set(MODES)
        for r in doc["results"][demo].values():
            assert r["trials"] == 2 and len(r["per_trial"]) == 2  # 2 eval prompts x 1 checkpoint
            _figures_recompute_from_records(r)
            assert r["null_prompt"]["trials"] == 2  # a still of each prompt's start, 1 checkpoint
        assert doc["robot_prompts"][demo]["xskill"]["trials"] == 2
    # the prompt design: the first two default held-out compositions, one prompt each
    from sim.compositions import DEFAULT_HOLDOUT

    assert doc["holdout"] == [list(c) for c in DEFAULT_HOLDOUT[:2]]
    assert doc["prompts_per_composition"] == {", ".join(c): 1 for c in sorted(DEFAULT_HOLDOUT[:2])}
    assert doc["blind_ceiling"]["exact_match"] == 0.5  # either composition matches one of two prompts
    assert doc["command"] is None  # the fixture called reproduce() itself: no command line
    manifest = json.loads((run / "manifest.json").read_text())
    for demo in DEMONSTRATORS:
        assert (Path(manifest["encoders"][demo]) / "checkpoints").is_dir()
        assert (Path(manifest["stores"][demo]) / "clips.sqlite").is_file()
        for mode in MODES:
            assert list((Path(manifest["policies"][demo][mode]) / "checkpoints").glob("step_*.pt"))
        # Imagine-Demo answered every robot episode of both rhyme modes.
        for metric in ("ot", "tcc"):
            answers = json.loads(
                (
                    Path(manifest["policies"][demo][f"rhyme-{metric}"])
                    / "prompts"
                    / f"imagined-{metric}.json"
                ).read_text()
            )
            assert answers and all(a["metric"] == metric for a in answers.values())
    report = (run / "REPORT.md").read_text()
    assert "RHyME-OT" in report and "sphere-hard" in report
    # 2 orderings x 3, RHyME-OT > XSkill (prompt-specific and exact), widest gap, OT recall on
    # hard, 3 robot-prompt checks: each one's verdict is the one its cells' figures give.
    targets = {t["target"]: t for t in doc["targets"]}
    assert len(targets) == 13
    res = doc["results"]
    for demo in DEMONSTRATORS:
        psr = {m: res[demo][m]["prompt_specific_recall"] for m in MODES}
        assert targets[f"{demo}: OraclePairing >= RHyME-OT"]["met"] == (psr["oracle"] >= psr["rhyme-ot"])
        assert targets[f"{demo}: RHyME-OT > RHyME-TCC"]["met"] == (psr["rhyme-ot"] > psr["rhyme-tcc"])
        robot = doc["robot_prompts"][demo]["xskill"]["task_recall"]
        assert targets[f"{demo}/xskill with robot prompts: task recall >= 80%"]["met"] == (robot >= 0.8)
    exact_gaps = [res[d]["rhyme-ot"]["exact_match"] - res[d]["xskill"]["exact_match"] for d in DEMONSTRATORS]
    assert targets["RHyME-OT > XSkill in exact match on every demonstrator"]["met"] == (min(exact_gaps) > 0)
    hard_recall = res["sphere-hard"]["rhyme-ot"]["task_recall"]
    assert targets["RHyME-OT task recall on sphere-hard >= 53%"]["met"] == (hard_recall >= 0.53)
    assert "RHyME-OT task recall on sphere-hard >= 53%" in report
    assert (run / "results.png").stat().st_size > 10_000
    per_trial = json.loads((run / "eval" / "sphere-hard" / "rhyme-ot.json").read_text())["per_trial"]
    assert [t["prompt_index"] for t in per_trial] == [0, 1]
    assert all(len(t["prompt_tasks"]) == 4 and t["steps"] == 96 for t in per_trial)
    assert all(
        t["seed"] == 50_000 + t["prompt_index"] and t["checkpoint"].startswith("step_") for t in per_trial
    )
    # the xskill row trained on the encoder's raw embeddings (a view: tiny's encoder whitens)
    assert manifest["policy_encoders"]["sphere-easy"] == {
        "xskill": manifest["encoders"]["sphere-easy"] + "+raw"
    }
    view = RunDir(manifest["policy_encoders"]["sphere-easy"]["xskill"])
    assert view.config_dict()["whiten"] is False
    assert view.meta()["view_of"] == manifest["encoders"]["sphere-easy"]
    stages = doc["stage_seconds"]  # where the time went, and all of it
    assert {
        "data",
        "encoder/sphere-hard",
        "store/sphere-hard",
        "policies/sphere-hard",
        "eval/sphere-hard",
    } <= set(stages)
    assert 0 < sum(stages.values()) <= doc["wall_time_s"] + 0.01 * len(stages)  # each rounded to 0.01 s
    assert doc["invocations"] == 1
    assert "| policies/sphere-easy |" in report


def _figures_recompute_from_records(cell: dict) -> None:
    """A cell's headline figures are the means of its per-trial records (one policy seed)."""
    from training.evaluation.metrics import exact_match, task_recall
    from training.evaluation.prompting import cross_recall

    rows = cell["per_trial"]
    comps = sorted({tuple(t["prompt_tasks"]) for t in rows})
    recall = [task_recall(t["prompt_tasks"], t["completed_tasks"]) for t in rows]
    exact = [float(exact_match(t["prompt_tasks"], t["completed_tasks"])) for t in rows]
    cross = [
        cross_recall(t["completed_tasks"], [c for c in comps if c != tuple(t["prompt_tasks"])]) for t in rows
    ]
    assert cell["task_recall"] == pytest.approx(sum(recall) / len(rows), abs=1e-12)
    assert cell["exact_match"] == pytest.approx(sum(exact) / len(rows), abs=1e-12)
    specific = (sum(recall) - sum(cross)) / len(rows)
    assert cell["prompt_specific_recall"] == pytest.approx(specific, abs=1e-12)
    nulls = cell["null_prompt"]["per_trial"]
    null_recall = sum(cross_recall(t["completed_tasks"], comps) for t in nulls) / len(nulls)
    assert cell["null_prompt"]["task_recall"] == pytest.approx(null_recall, abs=1e-12)
    assert cell["null_prompt"]["tasks_per_trial"] == sum(len(t["completed_tasks"]) for t in nulls) / len(
        nulls
    )


def test_rerun_reuses_every_stage(tiny_reproduction, tiny_dataset):
    """The CLI on a finished run trains nothing again and reports the same numbers."""
    run = tiny_reproduction
    first = json.loads((run / "results.json").read_text())
    before = first["results"]
    stamps = {p: p.stat().st_mtime_ns for p in run.glob("policies/*/*/checkpoints/*.pt")}
    env = {**os.environ, "MUJOCO_GL": "egl"}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "rhyme_cli",
            "reproduce",
            "--preset",
            "tiny",
            "--out",
            str(run),
            "--data",
            str(tiny_dataset),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    assert "| sphere-hard |" in out.stdout
    after = json.loads((run / "results.json").read_text())
    assert after["results"] == before
    assert after["command"] == f"rhyme reproduce --preset tiny --out {run} --data {tiny_dataset} --quiet"
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    # A resumed run adds its own (short) invocation to the whole run's time.
    assert after["invocations"] == 2 and after["wall_time_s"] > first["wall_time_s"]


def test_report_only_rewrites_the_report_from_disk_and_trains_nothing(tiny_reproduction, tmp_path):
    """``rhyme reproduce --report-only``: results.json from RUN/eval, the run's own config
    and timings; no data, encoder or policy stage runs (the copy holds none of them)."""
    import shutil

    from typer.testing import CliRunner

    from rhyme_cli import app

    run = tmp_path / "run"
    shutil.copytree(tiny_reproduction / "eval", run / "eval")
    for name in ("reproduce.json", "timings.json"):
        shutil.copy(tiny_reproduction / name, run / name)
    timings = (run / "timings.json").read_text()
    result = CliRunner().invoke(app, ["reproduce", "--preset", "small", "--out", str(run), "--report-only"])
    assert result.exit_code == 0, result.output
    full = json.loads((tiny_reproduction / "results.json").read_text())
    doc = json.loads((run / "results.json").read_text())
    assert doc["results"] == full["results"] and doc["targets"] == full["targets"]
    assert doc["preset"] == "tiny" and doc["invocations"] == full["invocations"]  # the run's, not --preset's
    assert (run / "timings.json").read_text() == timings and not (run / "policies").exists()
    assert (run / "REPORT.md").is_file() and (run / "results.png").is_file()
    empty = CliRunner().invoke(app, ["reproduce", "--out", str(tmp_path / "none"), "--report-only"])
    assert empty.exit_code != 0 and "holds no evaluations" in empty.output


def test_parallel_evaluation_matches_serial(tiny_reproduction):
    """Trials are seeded per prompt: two worker processes give exactly the serial answers."""
    from training.evaluation.evaluate import evaluate_policy

    manifest = json.loads((tiny_reproduction / "manifest.json").read_text())
    args = (
        manifest["policies"]["sphere-easy"]["rhyme-ot"],
        manifest["encoders"]["sphere-easy"],
        manifest["data"],
    )
    serial = evaluate_policy(*args, "sphere-easy", checkpoints=2, max_steps=48, progress=False)
    parallel = evaluate_policy(*args, "sphere-easy", checkpoints=2, max_steps=48, progress=False, workers=2)
    assert serial["trials"] == 4
    assert parallel["per_trial"] == serial["per_trial"]


def test_policies_of_several_seeds_train_in_parallel_jobs(tiny_dataset, tmp_path):
    """policy_jobs > 1 trains in worker processes; policy_seeds 2 trains and evaluates each
    cell twice, with seed k's run beside seed 0's, and reports the cell over both seeds."""
    import dataclasses

    from training.reproduce import PRESETS, reproduce

    cfg = dataclasses.replace(
        PRESETS["tiny"],
        policy_jobs=2,
        policy_seeds=2,
        demonstrators=("sphere-easy",),
        modes=("xskill", "rhyme-ot"),
        robot_eval_modes=("xskill",),
    )
    run = tmp_path / "run"
    doc = reproduce(cfg, run, data=tiny_dataset, progress=False)
    assert set(doc["results"]["sphere-easy"]) == {"xskill", "rhyme-ot"}
    for mode in ("xskill", "rhyme-ot"):
        for seed, name in ((0, mode), (1, f"{mode}-s1")):
            policy = run / "policies" / "sphere-easy" / name
            assert list((policy / "checkpoints").glob("step_000040.pt"))
            assert json.loads((policy / "config.json").read_text())["seed"] == seed
        cell = doc["results"]["sphere-easy"][mode]
        assert [s["seed"] for s in cell["seeds"]] == [0, 1] and cell["trials"] == 4
        assert cell["task_recall_seed_stderr"] is not None
    assert (run / "eval" / "sphere-easy" / "xskill-s1-robot.json").is_file()
    assert len(doc["robot_prompts"]["sphere-easy"]["xskill"]["seeds"]) == 2
    # the served model is seed 0's
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["policies"]["sphere-easy"]["rhyme-ot"] == str(
        run / "policies" / "sphere-easy" / "rhyme-ot"
    )
    assert "2 seeds, n=4" in (run / "REPORT.md").read_text()


def test_eval_cli_overrides_the_sampler_and_rejects_unknown_ones(tiny_reproduction, tmp_path):
    from typer.testing import CliRunner

    from rhyme_cli import app

    manifest = json.loads((tiny_reproduction / "manifest.json").read_text())
    common = [
        "eval",
        "--policy",
        manifest["policies"]["sphere-easy"]["xskill"],
        "--encoder",
        manifest["policy_encoders"]["sphere-easy"]["xskill"],
        "--data",
        manifest["data"],
        "--demonstrator",
        "sphere-easy",
        "--checkpoints",
        "1",
        "--max-prompts",
        "1",
        "--max-steps",
        "16",
        "--videos",
        "0",
        "--json",
    ]
    out = tmp_path / "ddim.json"
    result = CliRunner().invoke(
        app, [*common, "--sampler", "ddim", "--inference-steps", "3", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert (doc["sampler"], doc["inference_steps"], doc["trials"]) == ("ddim", 3, 1)
    assert doc["action_horizon"] is None  # the policy's own
    bad = CliRunner().invoke(app, [*common, "--sampler", "euler", "--out", str(tmp_path / "bad.json")])
    assert bad.exit_code != 0 and "unknown sampler" in bad.output
    assert not (tmp_path / "bad.json").exists()


def test_the_demo_preset_is_one_demonstrators_rhyme_ot_on_its_own_dataset():
    """What scripts/serve.sh builds: every stage's preset exists and keeps to sphere-easy."""
    from sim.presets import get_preset
    from training.encoder.config import preset as encoder_preset
    from training.policy.config import preset as policy_preset
    from training.reproduce import PRESETS

    cfg = PRESETS["demo"]
    data = get_preset(cfg.data_preset)
    assert cfg.demonstrators == ("sphere-easy",) and cfg.modes == ("rhyme-ot",)
    assert data.demonstrators == cfg.demonstrators and not data.robot_pairs  # RHyME-OT reads no pairs
    assert cfg.robot_eval_modes == () and cfg.eval_checkpoints == 1
    # the small models, fewer steps, no time cap that would make a build's length machine-dependent
    for name, lookup in (("encoder", encoder_preset), ("policy", policy_preset)):
        demo, small = lookup(getattr(cfg, f"{name}_preset")), lookup("small")
        assert demo.steps < small.steps and demo.max_minutes == 0.0, name
        assert (
            demo.replace(
                preset="small",
                steps=small.steps,
                max_minutes=small.max_minutes,
                checkpoint_every=small.checkpoint_every,
                keep_checkpoints=small.keep_checkpoints,
            )
            == small
        ), name


def test_the_results_table_is_every_evaluation_on_disk(tiny_reproduction, tmp_path):
    """``rhyme reproduce --demonstrator X`` on a finished run reports every evaluation in
    RUN/eval, earlier invocations' included; a cell's seed files pool into it."""
    import shutil

    from training.results import collect_evaluations

    shutil.copytree(tiny_reproduction / "eval", tmp_path / "eval")
    full = json.loads((tiny_reproduction / "results.json").read_text())
    results, robot = collect_evaluations(tmp_path)
    assert results == full["results"] and robot == full["robot_prompts"]
    assert list(results) == list(DEMONSTRATORS) and list(results["sphere-hard"]) == list(MODES)
    # a second seed of one cell (here: seed 0's trials, each completing exactly its prompt)
    seed0 = json.loads((tmp_path / "eval" / "sphere-easy" / "xskill.json").read_text())
    perfect = [
        {**t, "completed_tasks": t["prompt_tasks"], "recall": 1.0, "exact": True} for t in seed0["per_trial"]
    ]
    seed1 = {**seed0, "task_recall": 1.0, "per_trial": perfect}
    (tmp_path / "eval" / "sphere-easy" / "xskill-s1.json").write_text(json.dumps(seed1))
    (tmp_path / "eval" / "sphere-easy" / "notes.json").write_text("{}")  # not an evaluation
    cell = collect_evaluations(tmp_path)[0]["sphere-easy"]["xskill"]
    assert [s["seed"] for s in cell["seeds"]] == [0, 1] and cell["trials"] == 2 * seed0["trials"]
    assert cell["task_recall"] == pytest.approx((seed0["task_recall"] + 1.0) / 2)
    assert cell["task_recall_seed_stderr"] == pytest.approx((1.0 - seed0["task_recall"]) / 2)
    assert cell["exact_match"] == pytest.approx((seed0["exact_match"] + 1.0) / 2)


def test_q5_end_to_end_trains_and_scores_one_rhyme_ot_policy_per_share(
    tiny_reproduction, tiny_dataset, tmp_path
):
    """``rhyme reproduce-q5``: the reproduction's base encoder, one fine-tune, store, RHyME-OT
    policy and evaluation per share, and the curve document and figure."""
    import shutil

    from typer.testing import CliRunner

    from rhyme_cli import app

    run = tmp_path / "run"
    shutil.copytree(tiny_reproduction / "encoders" / "sphere-hard", run / "encoders" / "sphere-hard")
    base_stamps = {p: p.stat().st_mtime_ns for p in (run / "encoders").rglob("*.pt")}
    doc_path = tmp_path / "reproduce-q5.json"
    args = ["reproduce-q5", "--preset", "tiny", "--out", str(run), "--data", str(tiny_dataset)]
    args += ["--shares", "0,1", "--steps", "3", "--json", str(doc_path), "--quiet"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    doc = json.loads(doc_path.read_text())
    assert doc["shares"] == [0.0, 1.0] and doc["mode"] == "rhyme-ot"
    assert len(doc["task_recall"]) == len(doc["encoder_ot"]) == 2
    assert all(0.0 <= r <= 1.0 for r in doc["task_recall"]) and doc["trials"] == 2
    assert doc["command"].startswith("rhyme reproduce-q5 --preset tiny")
    root = run / "q5" / "sphere-hard"
    for name in ("share-000", "share-100"):
        assert list((root / "policies" / name / "checkpoints").glob("step_000040.pt"))
        assert (root / "stores" / name / "clips.sqlite").is_file()
        assert json.loads((root / "eval" / f"{name}.json").read_text())["trials"] == 2
        meta = RunDir(root / "policies" / name).meta()
        assert Path(meta["encoder"]).name == name  # each share's own encoder imagines and prompts
    assert (root / "q5.png").stat().st_size > 10_000
    assert {p: p.stat().st_mtime_ns for p in base_stamps} == base_stamps  # the base encoder reused


def test_encoder_set_changes_every_encoder_of_the_run_and_bad_fields_fail_first(tmp_path):
    """``--encoder-set whiten=true`` reaches the encoder config (and survives reproduce.json);
    an unknown field is refused with its name before any stage runs."""
    from typer.testing import CliRunner

    from rhyme_cli import app
    from training.reproduce import PRESETS, ReproduceConfig, encoder_config

    cfg = PRESETS["small"].replace(encoder_set=(("whiten", True), ("steps", 50)))
    assert not encoder_config(PRESETS["small"]).whiten and encoder_config(cfg).whiten
    assert encoder_config(cfg).steps == 50
    cfg.save(tmp_path / "reproduce.json")
    assert ReproduceConfig.load(tmp_path / "reproduce.json") == cfg
    out = tmp_path / "run"
    result = CliRunner().invoke(
        app, ["reproduce", "--preset", "tiny", "--out", str(out), "--encoder-set", "whitten=false"]
    )
    assert result.exit_code == 2 and "whitten" in result.output and not out.exists()
    from training.reproduce import check_encoder_set

    encoder = tmp_path / "encoders" / "sphere-easy"
    encoder.mkdir(parents=True)
    (encoder / "config.json").write_text(
        json.dumps({**encoder_config(PRESETS["small"]).to_dict(), "data": "d"})
    )
    check_encoder_set(PRESETS["small"], encoder)  # no encoder_set: nothing to compare
    check_encoder_set(
        PRESETS["small"].replace(encoder_set=(("whiten", False), ("jitter", [0.4, 0.4, 0.1, 0.1]))), encoder
    )
    with pytest.raises(ValueError, match="trained with whiten=False, not True"):
        check_encoder_set(cfg, encoder)
