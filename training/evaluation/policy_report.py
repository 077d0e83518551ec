"""``rhyme policy report``: how good a policy's controller is, apart from its prompt reading.

For each policy run (one per head) it measures, on a dataset and the encoder that embeds it:

* ``open_loop_rad``: on the held-out robot videos (``eval/robot``: compositions no training
  episode has), the mean absolute error per arm joint (rad) between the head's chunk and the
  expert's recorded actions, conditioned on the recorded observations and the video's own
  embedding ``z_t`` (what the head trains on); ``open_loop_predicted_rad`` the same with
  the SAT's prediction from the video as its prompt; ``hold_rad`` repeating the current
  joints, the floor any useful head must beat. Windows every ``stride`` steps.
* ``single_task``: success of each of the 7 tasks alone from the standard start, the skill
  given by ``true_skill.SkillOracle`` (``seeds`` starts x the last ``checkpoints``). Each
  trial gets ``SINGLE_TASK_BUDGET`` (2) times the steps the scripted expert takes to
  complete that task from the same start (measured per start: 55-96 steps for most tasks,
  108-154 for the kettle and the hinge cabinet), listed in ``single_task_budget``.
* ``four_task_true_skill_recall``: Task Recall on the held-out compositions (those of the
  robot eval prompts, one start per prompt), the skill given by the oracle.
* ``robot_prompt_recall``: Task Recall with the held-out robot videos as prompts, through the
  SAT (the reproduction's sanity row: ``rhyme eval --demonstrator robot``).
* ``train_minutes``, ``seconds_per_step`` (from the last checkpoint), ``act_ms_per_chunk``
  (one prompted ``act``, batch 1, one thread).

Rollouts run in ``workers`` processes (one torch thread each); trials are seeded, so the
numbers do not depend on the number of workers.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np
import torch

from rhyme_common.atomic import write_text_atomic
from rhyme_data.dataset import KitchenDataset
from sim.tasks import TASK_NAMES
from training.encoder.embed import load_embeddings
from training.encoder.identity import check_trained_on
from training.evaluation.evaluate import BASE_SEED, evaluate_policy
from training.evaluation.skill_trials import SkillTrial, expert_steps, run_skill_trials
from training.evaluation.summary import diagnostics, summarise
from training.policy.data import episode_skill_targets, skill_rule, snapshot_indices
from training.policy.env_runner import DEFAULT_MAX_STEPS
from training.policy.runner import Execution, PolicyRunner
from training.runs import read_checkpoint

ARM = slice(0, 7)
SINGLE_TASK_BUDGET = 2.0  # steps per single-task trial, in units of the expert's own from that start
SINGLE_TASK_SEED = 70_000
REPORTS = "reports"  # RUN/reports/<key>.json: one head's figures, reused by a later report
REPORT_VERSION = 3  # bump when a figure's definition changes, so cached figures are remeasured


def open_loop_errors(
    runner: PolicyRunner, data_dir: str | Path, encoder_run: str | Path, stride: int = 4
) -> dict[str, float]:
    """``{open_loop_rad, open_loop_predicted_rad, hold_rad, windows}`` over the held-out robot videos."""
    cfg, model = runner.cfg, runner.model
    emb = load_embeddings(encoder_run, data_dir, "eval", "robot")
    head, predicted, hold = [], [], []
    gen = torch.Generator().manual_seed(0)
    for ep in KitchenDataset(data_dir).episodes("eval", "robot"):
        states, actions, z = ep["states"].astype(np.float32), ep["actions"].astype(np.float32), emb[ep.path]
        n = len(states)
        ts = np.arange(0, n - 1, stride)
        obs = np.stack([states[np.clip(np.arange(t - cfg.obs_horizon + 1, t + 1), 0, n - 1)] for t in ts])
        snap = np.broadcast_to(z[snapshot_indices(n, cfg.snapshot)], (len(ts), cfg.snapshot, z.shape[1]))
        obs_t = torch.from_numpy(obs)
        with torch.no_grad():
            skill = episode_skill_targets(z, ep.segments, *skill_rule(cfg))[ts]
            direct = model.act_with_skill(obs_t, torch.from_numpy(skill), gen).numpy()
            prompted = model.act(obs_t, torch.from_numpy(np.ascontiguousarray(snap)), gen)[0].numpy()
        for i, t in enumerate(ts):
            rec = actions[t : t + cfg.pred_horizon, ARM]
            m = len(rec)
            head.append(np.abs(direct[i, :m, ARM] - rec).mean())
            predicted.append(np.abs(prompted[i, :m, ARM] - rec).mean())
            hold.append(np.abs(states[t, ARM] - rec).mean())
    if not head:
        raise ValueError(f"{data_dir}: no held-out robot videos (eval/robot) to measure open-loop error on")
    return {
        "open_loop_rad": round(float(np.mean(head)), 4),
        "open_loop_predicted_rad": round(float(np.mean(predicted)), 4),
        "hold_rad": round(float(np.mean(hold)), 4),
        "windows": len(head),
    }


def act_ms_per_chunk(runner: PolicyRunner, prompt: np.ndarray, calls: int = 30) -> float:
    """Milliseconds per prompted ``act`` (SAT + head), batch 1, one thread, after a warm-up call."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        session = runner.new_session(prompt, seed=0)
        obs = np.zeros(runner.cfg.obs_dim, dtype=np.float32)
        session.step(obs)
        started = time.perf_counter()
        for _ in range(calls):
            session.step(obs)
        return 1e3 * (time.perf_counter() - started) / calls
    finally:
        torch.set_num_threads(threads)


def report_head(
    run: str | Path,
    encoder_run: str | Path,
    data_dir: str | Path,
    checkpoints: int = 5,
    seeds: int = 4,
    workers: int = 2,
    progress: bool = True,
    execution: Execution | None = None,
) -> dict:
    """Every figure of the module docstring for one policy run (run as ``execution`` says).

    The figures are cached in ``RUN/reports/`` under what they depend on (the checkpoints,
    the dataset's card, the encoder's checkpoint, ``seeds``, ``execution``), so a report of
    several heads reuses a head measured before.
    """
    execution = execution or Execution()
    paths = PolicyRunner.checkpoints(run, checkpoints)
    if not paths:
        raise FileNotFoundError(f"{run}: no policy checkpoints")
    cached = Path(run) / REPORTS / f"{_report_key(paths, encoder_run, data_dir, seeds, execution)}.json"
    if cached.is_file():
        return json.loads(cached.read_text())
    out = _measure_head(run, paths, encoder_run, data_dir, checkpoints, seeds, workers, progress, execution)
    write_text_atomic(cached, json.dumps(out, indent=2) + "\n")
    return out


def _report_key(
    paths: list[Path], encoder_run: str | Path, data_dir: str | Path, seeds: int, execution: Execution
) -> str:
    from training.runs import latest_checkpoint

    encoder_ckpt = latest_checkpoint(encoder_run)
    what = {
        "checkpoints": [p.name for p in paths],
        "card": hashlib.sha256((Path(data_dir) / "card.json").read_bytes()).hexdigest(),
        "encoder": str(Path(encoder_run).resolve()),
        "encoder_checkpoint": encoder_ckpt.name if encoder_ckpt else None,
        "seeds": seeds,
        "execution": execution.given(),
        "version": REPORT_VERSION,
    }
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


def _measure_head(
    run: str | Path,
    paths: list[Path],
    encoder_run: str | Path,
    data_dir: str | Path,
    checkpoints: int,
    seeds: int,
    workers: int,
    progress: bool,
    execution: Execution,
) -> dict:
    runner = PolicyRunner.load(run, paths[-1], execution=execution)
    check_trained_on(runner.meta, encoder_run, run)
    state = read_checkpoint(paths[-1])
    out: dict = {"run": str(run), "head": runner.cfg.head, "mode": runner.cfg.mode, "step": runner.step}
    out["action_horizon"] = runner.cfg.action_horizon
    out.update(open_loop_errors(runner, data_dir, encoder_run))

    budgets = {
        (task, SINGLE_TASK_SEED + s): int(
            round(SINGLE_TASK_BUDGET * expert_steps(task, SINGLE_TASK_SEED + s))
        )
        for task in TASK_NAMES
        for s in range(seeds)
    }
    single_jobs = [
        SkillTrial(str(p), (task,), seed, budgets[task, seed], execution)
        for p in paths
        for (task, seed) in budgets
    ]
    single = run_skill_trials(single_jobs, data_dir, encoder_run, workers, "single task", progress)
    out["single_task"] = {
        task: round(float(np.mean([t["recall"] for t in single if t["prompted"] == [task]])), 3)
        for task in TASK_NAMES
    }
    out["single_task_trials"] = len(single) // len(TASK_NAMES)
    out["single_task_budget"] = {
        "rule": f"{SINGLE_TASK_BUDGET:g} x the scripted expert's steps from the same start",
        "steps": {task: [b for (t, _), b in budgets.items() if t == task] for task in TASK_NAMES},
    }

    prompts = list(KitchenDataset(data_dir).episodes("eval", "robot"))
    comp_jobs = [
        SkillTrial(str(p), tuple(ep.tasks), BASE_SEED + i, DEFAULT_MAX_STEPS, execution, ep.path)
        for p in paths
        for i, ep in enumerate(prompts)
    ]
    comps = run_skill_trials(comp_jobs, data_dir, encoder_run, workers, "4-task, true skill", progress)
    out["four_task_true_skill_recall"] = round(summarise(comps)["task_recall"], 4)
    out["four_task_true_skill"] = {**summarise(comps), "diagnostics": diagnostics(comps)}

    robot = evaluate_policy(
        run,
        encoder_run,
        data_dir,
        "robot",
        checkpoints=checkpoints,
        progress=progress,
        workers=workers,
        execution=execution,
    )
    out["robot_prompt_recall"] = round(robot["task_recall"], 4)
    out["robot_prompt"] = {k: robot[k] for k in ("task_recall", "task_imprecision", "trials", "diagnostics")}
    out["trials"] = robot["trials"]

    emb = load_embeddings(encoder_run, data_dir, "eval", "robot")
    # Significant digits, not decimals: a test-sized run trains in well under a second.
    out["train_minutes"] = float(f"{float(state['elapsed']) / 60:.4g}")
    out["seconds_per_step"] = float(f"{float(state['elapsed']) / max(1, int(state['step'])):.4g}")
    out["act_ms_per_chunk"] = round(act_ms_per_chunk(runner, emb[prompts[0].path]), 2)
    return out


def policy_report(
    runs: dict[str, str | Path],
    encoder_run: str | Path,
    data_dir: str | Path,
    command: str,
    checkpoints: int = 5,
    seeds: int = 4,
    workers: int = 2,
    progress: bool = True,
    execution: Execution | None = None,
) -> dict:
    """``{"heads": {name: figures}, "command", "dataset", "encoder"}`` for runs named by head."""
    ds = KitchenDataset(data_dir)
    heads = {
        name: report_head(run, encoder_run, data_dir, checkpoints, seeds, workers, progress, execution)
        for name, run in runs.items()
    }
    robot_n, robot_frames = ds.count("robot")
    return {
        "heads": heads,
        "command": command,
        "dataset": {
            "path": str(data_dir),
            "preset": ds.card.get("preset", {}).get("name"),
            "robot_episodes": robot_n,
            "robot_frames": robot_frames,
            "noisy_episodes": len(ds.card.get("noisy_episodes", [])),
            "noise_sigma": ds.card.get("preset", {}).get("noise_sigma"),
            "holdout": ds.card.get("holdout"),
        },
        "encoder": str(encoder_run),
    }
