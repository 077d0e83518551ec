"""`rhyme policy train / report / eval` (and its alias `rhyme eval`): thin commands over ``training.policy``
and ``training.evaluation``."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from rhyme_common.cli import fail
from training.cli.options import config_overrides

policy_app = typer.Typer(help="The prompt-conditioned policy: train, evaluate, report.", no_args_is_help=True)


@policy_app.command("train")
def policy_train(
    mode: str = typer.Option(
        ..., "--mode", help="xskill, xskill+whiten, rhyme-ot, rhyme-tcc or oracle (training.modes)."
    ),
    data: Path = typer.Option(..., "--data", help="Dataset directory."),
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run (its embeddings are the prompts)."),
    demonstrator: str = typer.Option(..., "--demonstrator", help="Whose play store / paired videos to use."),
    out: Path = typer.Option(..., "--out", help="Run directory (resumed if it holds checkpoints)."),
    preset_name: str = typer.Option("small", "--preset", help="tiny, demo, small or paper."),
    head: str | None = typer.Option(
        None, "--head", help="chunk or diffusion (default: the preset's; paper: diffusion)."
    ),
    store: Path | None = typer.Option(
        None,
        "--store",
        help="Play-clip store for Imagine-Demo (rhyme modes; built from the data if missing).",
    ),
    imagine_url: str | None = typer.Option(
        None, "--imagine-url", help="Use a running service's POST /imagine."
    ),
    steps: int | None = typer.Option(None, help="Override the preset's step count."),
    max_minutes: float | None = typer.Option(None, help="Stop after this much training time."),
    lr: float | None = typer.Option(None, "--lr", help="Override the peak learning rate."),
    checkpoint_every: int | None = typer.Option(
        None, "--checkpoint-every", help="Steps between checkpoints (default: the preset's)."
    ),
    keep_checkpoints: int | None = typer.Option(None, "--keep-checkpoints", help="0 keeps every checkpoint."),
    seed: int | None = typer.Option(None, help="Override the seed (weights, sampling, data order)."),
    threads: int | None = typer.Option(None, help="torch threads (0 = torch's default)."),
    noisy_episodes: bool | None = typer.Option(
        None, "--noisy-episodes/--clean-only", help="Train on the DART-noisy robot episodes too (default)."
    ),
    settings: list[str] = typer.Option(
        None, "--set", help="Any PolicyConfig field, KEY=VALUE (JSON value), e.g. --set skill_noise=0.2."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Train a policy on the robot episodes, prompted as the mode says."""
    from retrieval.errors import RetrievalError
    from training.policy.config import preset
    from training.policy.prompts import build_play_store
    from training.policy.trainer import train

    try:
        cfg = preset(
            preset_name,
            **config_overrides(
                settings,
                mode=mode,
                head=head,
                steps=steps,
                max_minutes=max_minutes,
                lr=lr,
                checkpoint_every=checkpoint_every,
                keep_checkpoints=keep_checkpoints,
                seed=seed,
                threads=threads,
                noisy_episodes=noisy_episodes,
            ),
        )
        if cfg.metric and imagine_url is None:
            store = store or out / "store"
            build_play_store(encoder, data, demonstrator, store)
        ckpt = train(cfg, data, encoder, demonstrator, out, store, imagine_url, progress=not quiet)
    except (ValueError, FileNotFoundError, RuntimeError, RetrievalError) as exc:
        fail(str(exc))
    typer.echo(f"checkpoint: {ckpt}")


@policy_app.command("report")
def policy_report_cmd(
    run: list[str] = typer.Option(
        ..., "--run", help="NAME=RUN, one per policy (e.g. chunk=runs/pol-chunk diffusion=runs/pol-diff)."
    ),
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run that embeds the dataset."),
    data: Path = typer.Option(
        ..., "--data", help="Dataset directory (robot episodes and robot eval prompts)."
    ),
    out: Path = typer.Option(..., "--out", help="JSON report to write."),
    checkpoints: int = typer.Option(5, help="Evaluate the last N checkpoints."),
    seeds: int = typer.Option(4, help="Starts per task (x checkpoints) for the single-task success."),
    workers: int = typer.Option(2, "--workers", help="Rollout processes (one torch thread each)."),
    action_horizon: int | None = typer.Option(
        None, "--action-horizon", help="Actions run per predicted chunk (default: each policy's own)."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Open-loop error, single-task and 4-task success with the true skill, robot-prompt recall, cost."""
    import shlex

    from training.evaluation.policy_report import policy_report
    from training.policy.runner import Execution

    runs: dict[str, str] = {}
    for spec in run:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            fail(f"--run takes NAME=RUN, got {spec!r}")
        runs[name] = path
    # Rebuilt from the parsed options: sys.argv belongs to the host process under CliRunner.
    args = [a for name, path in runs.items() for a in ("--run", f"{name}={path}")]
    args += ["--encoder", str(encoder), "--data", str(data), "--out", str(out)]
    args += ["--checkpoints", str(checkpoints), "--seeds", str(seeds), "--workers", str(workers)]
    args += ["--action-horizon", str(action_horizon)] if action_horizon else []
    command = "rhyme policy report " + " ".join(shlex.quote(a) for a in args)
    execution = Execution(action_horizon=action_horizon)
    try:
        document = policy_report(
            runs, encoder, data, command, checkpoints, seeds, workers, not quiet, execution
        )
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(document, indent=2) + "\n")
    for name, figures in document["heads"].items():
        typer.echo(
            f"{name}: open loop {figures['open_loop_rad']:.4f} rad (hold {figures['hold_rad']:.4f}), "
            f"single task min {min(figures['single_task'].values()):.2f}, "
            f"4-task true skill {figures['four_task_true_skill_recall']:.2f}, "
            f"robot prompts {figures['robot_prompt_recall']:.2f} ({figures['trials']} trials), "
            f"{figures['train_minutes']:.1f} min"
        )
    typer.echo(str(out))


def eval_command(
    policy: Path = typer.Option(..., "--policy", help="Policy run directory."),
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run that embeds the prompts."),
    data: Path = typer.Option(..., "--data", help="Dataset directory (its eval prompts)."),
    demonstrator: str = typer.Option(..., "--demonstrator", help="Whose prompts (or 'robot')."),
    checkpoints: int = typer.Option(5, help="Evaluate the last N checkpoints."),
    max_steps: int | None = typer.Option(None, help="Rollout horizon (default 400)."),
    max_prompts: int | None = typer.Option(None, help="Use only the first N prompts."),
    videos: int = typer.Option(2, help="Save this many rollouts as MP4 under the policy run."),
    out: Path | None = typer.Option(None, "--out", help="Write the full result JSON here."),
    workers: int = typer.Option(1, "--workers", help="Rollout processes (one torch thread each)."),
    inference_steps: int | None = typer.Option(
        None, "--inference-steps", help="Denoising network calls per chunk (default: the policy's own)."
    ),
    sampler: str | None = typer.Option(None, "--sampler", help="ddpm or ddim (default: the policy's own)."),
    action_horizon: int | None = typer.Option(
        None, "--action-horizon", help="Actions run per predicted chunk (default: the policy's own)."
    ),
    null_prompts: int = typer.Option(
        6,
        "--null-prompts",
        help="Null-prompt control rollouts per checkpoint (a still start frame; 0: none).",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON only."),
) -> None:
    """Task Recall and Task Imprecision over prompts x checkpoints, with prompt-specific recall, exact match
    and the null-prompt control."""
    from training.evaluation.evaluate import evaluate_policy, write_result
    from training.evaluation.summary import headline, headline_text
    from training.policy.env_runner import DEFAULT_MAX_STEPS
    from training.policy.runner import Execution

    try:
        result = evaluate_policy(
            policy,
            encoder,
            data,
            demonstrator,
            checkpoints=checkpoints,
            max_steps=max_steps or DEFAULT_MAX_STEPS,
            max_prompts=max_prompts,
            videos=videos,
            video_dir=policy / "videos",
            progress=not as_json,
            workers=workers,
            execution=Execution(inference_steps, sampler, action_horizon),
            null_prompts=null_prompts,
        )
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    write_result(result, out or policy / f"eval-{demonstrator}.json")
    summary = headline(result)
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        typer.echo(headline_text(demonstrator, summary))
