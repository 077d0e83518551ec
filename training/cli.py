"""`rhyme encoder ...`, `rhyme policy ...` and `rhyme reproduce` (thin: the work lives in ``training``).

``register(app)`` adds one Typer sub-app per component (``encoder``, ``policy``) and the
top-level commands. ``rhyme policy eval`` is the policy evaluation; ``rhyme eval`` stays as
its alias. Heavy imports (torch) happen inside the command bodies so that ``rhyme --help``
stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from rhyme_common.cli import fail

encoder_app = typer.Typer(
    help="The vision encoder phi: train, embed, evaluate retrieval.", no_args_is_help=True
)


def parse_settings(items: list[str]) -> dict:
    """``["a=1", "b=[2, 3]", "c=ddpm"]`` -> ``{"a": 1, "b": [2, 3], "c": "ddpm"}`` (JSON, else text)."""
    out: dict = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set takes KEY=VALUE, got {item!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key.strip()] = tuple(value) if isinstance(value, list) else value
    return out


def config_overrides(items: list[str] | None, **options) -> dict:
    """The ``--set KEY=VALUE`` items with the command's own options (those given) merged in.

    A field given both ways with different values is an error that names both, rather than
    Python's "got multiple values for keyword argument".
    """
    out = parse_settings(items or [])
    for key, value in options.items():
        if value is None:
            continue
        if key in out and out[key] != value:
            raise ValueError(
                f"--set {key}={out[key]!r} contradicts --{key.replace('_', '-')} {value!r}; give one"
            )
        out[key] = value
    return out


@encoder_app.command("train")
def encoder_train(
    data: Path = typer.Option(..., "--data", help="Dataset directory (rhyme data generate)."),
    demonstrator: str = typer.Option(..., "--demonstrator", help="Whose play videos to train on."),
    preset_name: str = typer.Option("small", "--preset", help="tiny, demo, small or paper."),
    out: Path = typer.Option(..., "--out", help="Run directory (resumed if it holds checkpoints)."),
    steps: int | None = typer.Option(None, help="Override the preset's step count."),
    max_minutes: float | None = typer.Option(None, help="Stop after this much training time (0 = no limit)."),
    seed: int | None = typer.Option(None, help="Override the seed."),
    threads: int | None = typer.Option(None, help="torch threads (0 = torch's default)."),
    task_weight: float | None = typer.Option(
        None, help="Weight of the OT task-alignment loss (needs paired data)."
    ),
    settings: list[str] = typer.Option(
        None, "--set", help="Any EncoderConfig field, KEY=VALUE (JSON value), e.g. --set sampling=spread."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Train phi on unpaired robot videos plus one demonstrator's play videos."""
    from training.encoder.config import preset
    from training.encoder.trainer import train

    try:
        cfg = preset(
            preset_name,
            **config_overrides(
                settings,
                steps=steps,
                max_minutes=max_minutes,
                seed=seed,
                threads=threads,
                task_weight=task_weight,
            ),
        )
        ckpt = train(cfg, data, demonstrator, out, progress=not quiet)
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(f"checkpoint: {ckpt}")


@encoder_app.command("embed")
def encoder_embed(
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run directory."),
    data: Path = typer.Option(..., "--data", help="Dataset directory."),
    split: list[str] = typer.Option(None, "--split", help="Only these splits (robot, play, paired, eval)."),
    force: bool = typer.Option(False, "--force", help="Recompute cached files."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Write [T, D] embeddings of every video in the dataset (cached under RUN/embeddings/)."""
    from rhyme_data.dataset import KitchenDataset
    from training.encoder.embed import embed_dataset, split_files

    try:
        which = None
        if split:
            which = [(s, d) for s, d, _ in split_files(KitchenDataset(data)) if s in set(split)]
        folder = embed_dataset(encoder, data, which, progress=not quiet, force=force)
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(str(folder))


@encoder_app.command("view")
def encoder_view_cmd(
    encoder: Path = typer.Option(..., "--encoder", help="Trained encoder run."),
    out: Path = typer.Option(..., "--out", help="The view's run directory."),
    whiten: bool = typer.Option(
        ..., "--whiten/--no-whiten", help="Whiten per embodiment (ours) or not (the paper's raw embeddings)."
    ),
) -> None:
    """Make a view of an encoder run: its checkpoints, with whitening switched on or off."""
    from training.encoder.views import encoder_view

    try:
        view = encoder_view(encoder, out, whiten)
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(str(view))


@encoder_app.command("whiten")
def encoder_whiten(
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run directory (its config has whiten on)."),
    videos: Path = typer.Option(
        ..., "--videos", help="A folder of one embodiment's videos (MP4, WebM, GIF, .npz)."
    ),
    embodiment: str = typer.Option(
        ..., "--embodiment", help="Its name, as uploads will give it (e.g. human)."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Fit per-embodiment whitening for a new embodiment from its unlabelled videos (RUN/whitening/)."""
    from rhyme_data.video_decode import VideoError, VideoLimits, decode_video
    from training.encoder.embed import run_whitens, whiten_from_videos
    from training.encoder.model import load_encoder

    try:
        _, cfg, _ = load_encoder(encoder)
        if not run_whitens(encoder):
            raise ValueError(f"{encoder} does not whiten its embeddings (whiten is off in its config)")
        files = sorted(f for f in videos.iterdir() if f.is_file() and not f.name.startswith("."))
        if not files:
            raise FileNotFoundError(f"{videos}: no video files")
        limits = VideoLimits()  # as the service decodes uploads: resampled to the control rate
        # decoded lazily: whiten_from_videos refuses a known embodiment before reading any
        clips = (decode_video(f.read_bytes(), cfg.resize, limits, f.name) for f in files)
        fitted = whiten_from_videos(encoder, embodiment, clips, progress=not quiet)
    except (ValueError, FileNotFoundError, VideoError) as exc:
        fail(str(exc))
    frames = (fitted.frames or {}).get(embodiment)
    typer.echo(
        f"{embodiment}: whitening fitted on {frames} frames of {len(files)} videos; run has {fitted.embodiments}"
    )


@encoder_app.command("eval")
def encoder_eval(
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run directory."),
    data: Path = typer.Option(..., "--data", help="Dataset directory."),
    demonstrator: list[str] = typer.Option(
        None, "--demonstrator", help="Demonstrators to evaluate (default: the one the run trained on; 'all')."
    ),
    figures: str | None = typer.Option(
        None, help="Path prefix for the t-SNE and OT-cost PNGs (default: RUN/eval-)."
    ),
    frames: int = typer.Option(30, help="Frames every sequence is resampled to."),
    max_queries: int | None = typer.Option(None, help="Evaluate a random subset of queries."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON only."),
    whiten: bool | None = typer.Option(
        None, "--whiten/--no-whiten", help="Per-embodiment whitening of z (default: the run's config)."
    ),
) -> None:
    """Top-1 task accuracy of retrieving demonstrator clips for robot segments: OT, TCC, frame-level."""
    from rhyme_data.dataset import KitchenDataset
    from training.encoder.evaluate import evaluate_run
    from training.runs import CONFIG

    try:
        demos = list(demonstrator or [])
        if demos == ["all"]:
            demos = KitchenDataset(data).demonstrators
        if not demos:
            meta_path = encoder / CONFIG
            if not meta_path.is_file():
                raise FileNotFoundError(f"{encoder}: no config.json; pass --demonstrator")
            demos = [json.loads(meta_path.read_text())["demonstrator"]]
        prefix = figures if figures is not None else str(encoder / "eval-")
        result = evaluate_run(
            encoder, data, demos, prefix, frames, max_queries, progress=not as_json, whiten=whiten
        )
    except (ValueError, FileNotFoundError, KeyError) as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json.dumps(result))
        return
    for demo, r in result.items():
        accs = "  ".join(f"{m} {r[m]:.1%}" for m in ("ot", "tcc", "frame_centroid", "frame_best"))
        typer.echo(f"{demo}: {accs}  ({r['queries']} queries, {r['clips']} clips)")


@encoder_app.command("q5")
def encoder_q5(
    encoder: Path = typer.Option(..., "--encoder", help="The unpaired encoder run to fine-tune."),
    data: Path = typer.Option(..., "--data", help="Dataset directory (with paired episodes)."),
    demonstrator: str = typer.Option(..., "--demonstrator", help="Whose paired episodes to fine-tune on."),
    out: Path = typer.Option(..., "--out", help="Folder for one fine-tuned run per share (resumed)."),
    shares: str = typer.Option("0,0.1,0.25,0.5,1", help="Comma-separated shares of the paired episodes."),
    steps: int = typer.Option(500, help="Fine-tuning steps per share (the same for every share)."),
    task_weight: float = typer.Option(1.0, help="Weight of the OT task-alignment loss when a share > 0."),
    max_queries: int | None = typer.Option(None, help="Evaluate a random subset of queries."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the curve as JSON here."),
    figure: Path | None = typer.Option(None, help="Write the curve as a PNG here."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bars."),
    whiten: bool | None = typer.Option(
        None,
        "--whiten/--no-whiten",
        help="Per-embodiment whitening in every share (default: the base run's).",
    ),
) -> None:
    """The paper's Q5: retrieval accuracy against the share of paired clips used to fine-tune."""
    from training.encoder.q5 import paired_share_curve

    try:
        values = tuple(float(v) for v in shares.split(",") if v.strip())
        curve = paired_share_curve(
            encoder,
            data,
            demonstrator,
            out,
            values,
            steps,
            task_weight,
            max_queries,
            figure,
            not quiet,
            whiten,
        )
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    curve["command"] = (
        f"rhyme encoder q5 --encoder {encoder} --data {data} --demonstrator {demonstrator} --out {out} "
        f"--shares {shares} --steps {steps} --task-weight {task_weight:g}"
        + (f" --max-queries {max_queries}" if max_queries else "")
        + ({True: " --whiten", False: " --no-whiten"}[whiten] if whiten is not None else "")
    )
    text = json.dumps(curve, indent=2)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(text + "\n")
    typer.echo(text)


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
    from training.policy.runner import DEFAULT_MAX_STEPS, Execution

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
    summary = eval_summary(result)
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        typer.echo(eval_summary_text(demonstrator, summary))


def eval_summary(result: dict) -> dict:
    """The headline figures of an evaluation (no per-trial records)."""
    keys = (
        "task_recall",
        "task_recall_stderr",
        "task_imprecision",
        "prompt_specific_recall",
        "prompt_specific_recall_stderr",
        "exact_match",
        "exact_match_stderr",
        "trials",
        "blind_ceiling",
    )
    summary = {k: result.get(k) for k in keys}
    null = result.get("null_prompt")
    summary["null_prompt"] = None if null is None else {k: v for k, v in null.items() if k != "per_trial"}
    return summary


def eval_summary_text(demonstrator: str, s: dict) -> str:
    def pct(key: str) -> str:
        value, se = s.get(key), s.get(f"{key}_stderr")
        return "-" if value is None else f"{value:.1%}" + (f" ± {se:.1%}" if se is not None else "")

    lines = [
        f"{demonstrator} ({s['trials']} trials): prompt-specific recall {pct('prompt_specific_recall')}, "
        f"exact match {pct('exact_match')}, task recall {pct('task_recall')}, "
        f"task imprecision {s['task_imprecision']:.1%}"
    ]
    if s.get("null_prompt"):
        n = s["null_prompt"]
        lines.append(
            f"  null prompt ({n['trials']} trials): task recall {n['task_recall']:.1%}, "
            f"{n['tasks_per_trial']:.2f} tasks per trial"
        )
    if s.get("blind_ceiling"):
        b = s["blind_ceiling"]
        lines.append(
            f"  blind ceiling of these prompts: task recall {b['task_recall']:.1%}, exact match {b['exact_match']:.1%}"
        )
    return "\n".join(lines)


def command_line() -> str:
    """This invocation as a ``rhyme ...`` command line (what a results file names as its command)."""
    import shlex
    import sys

    return " ".join(["rhyme", *(shlex.quote(a) for a in sys.argv[1:])])


def reproduce_command(
    preset_name: str = typer.Option("small", "--preset", help="tiny, demo, small or paper."),
    out: Path = typer.Option(..., "--out", help="Run directory (resumed if it exists)."),
    data: Path | None = typer.Option(
        None, "--data", help="Use this complete dataset instead of generating one."
    ),
    workers: int | None = typer.Option(None, "--workers", help="Data-generation processes."),
    demonstrator: list[str] = typer.Option(None, "--demonstrator", help="Only these demonstrators."),
    mode: list[str] = typer.Option(None, "--mode", help="Only these modes."),
    policy_seeds: int | None = typer.Option(
        None,
        "--policy-seeds",
        min=1,
        help="Policies per cell (seeds 0..N-1); cells report mean ± SE over seeds (default: the preset's).",
    ),
    encoder_set: list[str] = typer.Option(
        None,
        "--encoder-set",
        help="An EncoderConfig field for every encoder of the run, KEY=VALUE (JSON value), "
        "e.g. --encoder-set whiten=false (the paper's unwhitened embeddings); an encoder already "
        "in --out trained otherwise is refused.",
    ),
    report_only: bool = typer.Option(
        False,
        "--report-only",
        help="Only rewrite results.json / REPORT.md / results.png from the run's evaluations on disk.",
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Data -> encoders -> stores -> imagined pairs -> 4 modes x 3 demonstrators -> evaluation -> report."""
    from rhyme_common.configs import preset
    from training.report import markdown_table
    from training.reproduce import PRESETS, encoder_config, report_from_disk, reproduce

    if report_only:
        try:
            document = report_from_disk(out, command_line())
        except (ValueError, FileNotFoundError) as exc:
            fail(str(exc))
        typer.echo(markdown_table(document["results"]))
        typer.echo(f"results: {out / 'results.json'}  report: {out / 'REPORT.md'}")
        return

    try:
        cfg = preset(PRESETS, preset_name)
    except ValueError as exc:
        fail(str(exc))
    changes: dict = {}
    if workers:
        changes["workers"] = workers
    if demonstrator:
        changes["demonstrators"] = tuple(demonstrator)
    if mode:
        changes["modes"] = tuple(mode)
    if policy_seeds:
        changes["policy_seeds"] = policy_seeds
    try:
        if encoder_set:
            changes["encoder_set"] = tuple(parse_settings(encoder_set).items())
            # an unknown field or a bad value fails here, before any stage runs
            encoder_config(cfg.replace(**changes))
        document = reproduce(cfg.replace(**changes), out, data, progress=not quiet, command=command_line())
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(markdown_table(document["results"]))
    typer.echo(f"results: {out / 'results.json'}  report: {out / 'REPORT.md'}")


def reproduce_q5_command(
    preset_name: str = typer.Option("small", "--preset", help="tiny, small or paper (as `rhyme reproduce`)."),
    out: Path = typer.Option(
        ..., "--out", help="Run directory (a `rhyme reproduce` run reuses its encoder)."
    ),
    data: Path | None = typer.Option(
        None, "--data", help="Use this complete dataset instead of generating one."
    ),
    demonstrator: str = typer.Option("sphere-hard", "--demonstrator", help="Whose paired clips fine-tune."),
    shares: str = typer.Option("0,0.1,0.25,0.5,1", help="Comma-separated shares of the paired episodes."),
    steps: int = typer.Option(500, help="Encoder fine-tuning steps per share (the same for every share)."),
    task_weight: float = typer.Option(1.0, help="Weight of the OT task-alignment loss when a share > 0."),
    json_out: Path | None = typer.Option(None, "--json", help="Also write the curve document here."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bars."),
) -> None:
    """The paper's Q5 end to end: RHyME-OT task recall against the share of paired clips."""
    from rhyme_common.configs import preset
    from training.reproduce import PRESETS
    from training.reproduce_q5 import reproduce_q5

    try:
        cfg = preset(PRESETS, preset_name)
        values = tuple(float(v) for v in shares.split(",") if v.strip())
        document = reproduce_q5(cfg, out, data, demonstrator, values, steps, task_weight, progress=not quiet)
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    document["command"] = (
        f"rhyme reproduce-q5 --preset {preset_name} --out {out}"
        + (f" --data {data}" if data else "")
        + f" --demonstrator {demonstrator} --shares {shares} --steps {steps} --task-weight {task_weight:g}"
    )
    text = json.dumps(document, indent=2)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(text + "\n")
    for share, recall, se in zip(
        document["shares"], document["task_recall"], document["task_recall_stderr"], strict=True
    ):
        typer.echo(f"paired share {share:.0%}: task recall {recall:.1%} ± {(se or 0):.1%}")
    typer.echo(f"curve: {Path(out) / 'q5' / demonstrator / 'q5.json'}")


# Sub-apps and top-level commands of the training package.
_SUBAPPS: tuple[tuple[str, typer.Typer], ...] = (("encoder", encoder_app), ("policy", policy_app))


def register(app: typer.Typer) -> None:
    """Add the training package's command groups to the top-level ``rhyme`` app."""
    policy_app.command("eval")(eval_command)
    for name, sub in _SUBAPPS:
        app.add_typer(sub, name=name)
    app.command("reproduce")(reproduce_command)
    app.command("reproduce-q5")(reproduce_q5_command)
    app.command("eval", help="Alias of `rhyme policy eval`: Task Recall and Task Imprecision.")(eval_command)
