"""``rhyme reproduce``: the paper's simulation experiment, one stage after another.

    data -> encoder per demonstrator -> play store -> imagined pairs
         -> 5 modes x 3 demonstrators of policies -> evaluation -> results, manifest, report

Every stage writes under ``RUN/`` and is skipped when its output is already there, so an
interrupted run resumes where it stopped (trainers resume from their last checkpoint)::

    RUN/data/                         the dataset (or --data DIR, used as is)
    RUN/encoders/<demo>/              encoder runs (with their embedding caches)
    RUN/encoders/<demo>+raw|+whiten/  views of it for a mode defined on the other embeddings
    RUN/stores/<demo>/                play-clip stores for Imagine-Demo
    RUN/policies/<demo>/<mode>/       policy runs (imagined prompts under prompts/)
    RUN/policies/<demo>/<mode>-s<k>/  ... trained with policy seed k >= 1 (``policy_seeds``)
    RUN/eval/<demo>/<mode>.json       evaluation with demonstrator prompts (-s<k>: seed k)
    RUN/eval/<demo>/<mode>-robot.json  ... with held-out robot prompts (sanity check)
    RUN/results.json, RUN/manifest.json, RUN/REPORT.md, RUN/results.png
    RUN/commands.txt                  every invocation's command line (results.json's "command")

Each mode's policies train on the embeddings the mode is defined on
(``training.modes.encoder_whitening``): the ``xskill`` row on the encoder's raw embeddings
(the paper's XSkill), ``xskill+whiten`` on embeddings whitened per embodiment, the others on
the encoder as its preset trained it. One encoder is trained per demonstrator; a mode that
needs the other embeddings gets a view of it (``training.encoder.views``).

With ``policy_seeds`` k > 1 every cell is trained k times (same encoder, store and imagined
pairs; only the policy's seed changes) and reported as the mean over seeds with its standard
error over seeds, which is what decides whether one mode beats another (training.report).
The served model (manifest) is seed 0's.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from rhyme_common.configs import Config
from sim.constants import EVAL_STEPS
from training.manifest import Manifest
from training.modes import MODES, encoder_whitening
from training.results import (
    DEMONSTRATORS,
    eval_path,
    policy_dir,
    record_command,
    write_results,
)
from training.stage_times import StageTimes, recorded_times

if TYPE_CHECKING:
    from training.encoder.config import EncoderConfig


@dataclass(frozen=True)
class ReproduceConfig(Config):
    what: ClassVar[str] = "reproduce config"

    preset: str
    data_preset: str
    encoder_preset: str
    policy_preset: str
    encoder_steps: int | None = None  # None: the encoder preset's
    # EncoderConfig fields changed from the encoder preset's for every encoder of the run, e.g.
    # (("whiten", False),): the paper's unwhitened embeddings (docs/RESULTS.md).
    encoder_set: tuple[tuple[str, Any], ...] = ()
    policy_steps: int | None = None
    eval_checkpoints: int = 5
    eval_max_steps: int = EVAL_STEPS
    eval_prompts: int | None = None  # None: every eval prompt of the dataset
    videos: int = 2  # rollouts saved as MP4 per policy
    robot_eval_modes: tuple[str, ...] = ("xskill",)
    workers: int = 2  # data-generation processes
    eval_workers: int = 1  # rollout processes (one torch thread each)
    policy_jobs: int = 1  # policies trained at once, one process each (the small nets use one thread)
    policy_seeds: int = 1  # policies per cell, seeds 0..k-1 (a cell's spread over seeds needs k >= 2)
    demonstrators: tuple[str, ...] = DEMONSTRATORS
    modes: tuple[str, ...] = MODES

    def __post_init__(self) -> None:
        if self.policy_seeds < 1:
            raise ValueError(f"policy_seeds must be >= 1, got {self.policy_seeds}")


PRESETS = {
    # The test pipeline: every stage really runs, on toy sizes (minutes on 2 cores).
    "tiny": ReproduceConfig(
        "tiny", "tiny", "tiny", "tiny", policy_steps=40, eval_checkpoints=1, eval_max_steps=96, videos=0
    ),
    # The CPU reproduction (hours on 2 cores, resumable).
    "small": ReproduceConfig("small", "small", "small", "small", eval_workers=2, policy_jobs=2),
    # The served demo (scripts/serve.sh's first run): sphere-easy's RHyME-OT policy only, and
    # its 3 eval prompts once, so that results.json says what the served model does.
    "demo": ReproduceConfig(
        "demo",
        "demo",
        "demo",
        "demo",
        eval_checkpoints=1,
        videos=1,
        robot_eval_modes=(),
        eval_workers=2,
        demonstrators=("sphere-easy",),
        modes=("rhyme-ot",),
    ),
    "paper": ReproduceConfig("paper", "paper", "paper", "paper"),
}


def log(message: str) -> None:
    from tqdm.auto import tqdm

    tqdm.write(f"[reproduce {time.strftime('%H:%M:%S')}] {message}")


def _finished(run: Path, steps: int, max_minutes: float = 0.0) -> bool:
    """Whether a trainer's run reached its step count or its time budget (so a rerun skips it)."""
    from training.runs import latest_checkpoint, read_checkpoint

    last = latest_checkpoint(run)
    if last is None:
        return False
    state = read_checkpoint(last)
    out_of_time = max_minutes > 0 and float(state.get("elapsed", 0.0)) >= 60 * max_minutes
    return int(state["step"]) >= steps or out_of_time


def stage_data(cfg: ReproduceConfig, run: Path, data: Path | None, progress: bool) -> Path:
    from rhyme_data.dataset import CARD
    from sim.generate import generate

    if data is not None:
        card = json.loads((data / CARD).read_text())
        if card.get("status") != "complete":
            raise ValueError(f"{data} is not a complete dataset (status {card.get('status')!r})")
        return data
    out = run / "data"
    log(f"data: {cfg.data_preset} preset -> {out}")
    generate(cfg.data_preset, out, workers=cfg.workers, progress=progress)
    return out


def encoder_config(cfg: ReproduceConfig) -> EncoderConfig:
    """The encoder preset with the run's ``encoder_steps`` and ``encoder_set`` applied."""
    from training.encoder.config import preset

    return preset(cfg.encoder_preset, **{"steps": cfg.encoder_steps, **dict(cfg.encoder_set)})


def check_encoder_set(cfg: ReproduceConfig, encoder: Path) -> None:
    """Refuse an encoder already in the run that was trained with other ``encoder_set`` values
    (resuming would silently keep its own)."""
    from training.runs import RunDir

    if not cfg.encoder_set or not RunDir(encoder).has_config():
        return
    saved = RunDir(encoder).config_dict()
    wanted = json.loads(json.dumps(encoder_config(cfg).to_dict()))  # tuples as the saved lists
    for key, _ in cfg.encoder_set:
        if key in saved and saved[key] != wanted[key]:
            raise ValueError(
                f"{encoder} was trained with {key}={saved[key]!r}, not {wanted[key]!r}: "
                "give a new --out for other encoder settings"
            )


def stage_encoder(cfg: ReproduceConfig, run: Path, data: Path, demo: str, progress: bool) -> Path:
    from training.encoder.trainer import train

    enc_cfg = encoder_config(cfg)
    out = run / "encoders" / demo
    check_encoder_set(cfg, out)
    if not _finished(out, enc_cfg.steps, enc_cfg.max_minutes):
        log(f"encoder {demo}: {enc_cfg.steps} steps -> {out}")
        train(enc_cfg, data, demo, out, progress=progress)
    embed_for_policies(out, data, demo, progress)
    return out


def mode_encoder(encoder: Path, data: Path, demo: str, mode: str, progress: bool) -> Path:
    """The encoder run ``mode``'s policies train and are evaluated on: ``encoder`` itself, or
    a view of it whitened (or not) as the mode is defined (made, and embedded, once)."""
    from training.encoder.embed import run_whitens
    from training.encoder.views import encoder_view, view_path

    wanted = encoder_whitening(mode)
    if wanted is None or wanted == run_whitens(encoder):
        return encoder
    view = encoder_view(encoder, view_path(encoder, wanted), wanted, data)
    embed_for_policies(view, data, demo, progress)
    return view


def embed_for_policies(encoder: Path, data: Path, demo: str, progress: bool) -> None:
    """Cache the embeddings the policies and evaluations read: robot, this demonstrator's
    play/paired/eval videos and the robot eval prompts."""
    from training.encoder.embed import embed_dataset

    which = [("robot", None), ("play", demo), ("paired", demo), ("eval", demo), ("eval", "robot")]
    embed_dataset(encoder, data, which, progress=progress)


def stage_store(run: Path, data: Path, encoder: Path, demo: str, out: Path | None = None) -> Path:
    from training.policy.prompts import build_play_store

    out = out or run / "stores" / demo
    build_play_store(encoder, data, demo, out)
    return out


def stage_policy(
    cfg: ReproduceConfig,
    run: Path,
    data: Path,
    encoder: Path,
    store: Path,
    demo: str,
    mode: str,
    progress: bool,
    out: Path | None = None,
    seed: int = 0,
) -> Path:
    from training.policy.config import preset
    from training.policy.trainer import train

    pol_cfg = preset(cfg.policy_preset, mode=mode, steps=cfg.policy_steps, seed=seed)
    out = out or policy_dir(run, demo, mode, seed)
    if not _finished(out, pol_cfg.steps, pol_cfg.max_minutes):
        log(f"policy {demo}/{mode} seed {seed}: {pol_cfg.steps} steps -> {out}")
        train(pol_cfg, data, encoder, demo, out, store_dir=store, progress=progress)
    return out


def train_policies(
    cfg: ReproduceConfig,
    run: Path,
    data: Path,
    encoders: dict[str, Path],
    store: Path,
    demo: str,
    progress: bool,
) -> dict[tuple[str, int], Path]:
    """``{(mode, seed): run}``: every mode's policies for one demonstrator (each on its
    ``encoders[mode]``), ``policy_jobs`` at a time in worker processes. Seed-major, so a run
    stopped early has whole rows of seed 0."""
    common = dict(cfg=cfg, run=run, data=data, store=store, demo=demo)
    jobs = {
        (mode, seed): {**common, "encoder": encoders[mode], "mode": mode, "seed": seed}
        for seed in range(cfg.policy_seeds)
        for mode in cfg.modes
    }
    return run_policy_jobs(cfg.policy_jobs, jobs, progress)


def run_policy_jobs(n_jobs: int, jobs: dict[Any, dict], progress: bool) -> dict[Any, Path]:
    """``{key: stage_policy(**kwargs)}`` for ``jobs = {key: kwargs}``, ``n_jobs`` at a time in
    spawned processes (one torch thread each; no progress bars from the workers)."""
    if n_jobs <= 1:
        return {key: stage_policy(**kwargs, progress=progress) for key, kwargs in jobs.items()}
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(n_jobs, mp.get_context("spawn")) as pool:
        futures = {key: pool.submit(stage_policy, **kwargs, progress=False) for key, kwargs in jobs.items()}
        return {key: future.result() for key, future in futures.items()}


def stage_eval(
    cfg: ReproduceConfig,
    run: Path,
    data: Path,
    encoder: Path,
    policy: Path,
    demo: str,
    mode: str,
    prompts_of: str,
    progress: bool,
    path: Path | None = None,
    seed: int = 0,
) -> dict:
    from training.evaluation.evaluate import evaluate_policy, write_result

    path = path or eval_path(run, demo, mode, seed, prompts_of)
    if path.is_file():
        return json.loads(path.read_text())
    log(f"eval {demo}/{mode} seed {seed} with {prompts_of} prompts")
    result = evaluate_policy(
        policy,
        encoder,
        data,
        prompts_of,
        checkpoints=cfg.eval_checkpoints,
        max_steps=cfg.eval_max_steps,
        max_prompts=cfg.eval_prompts,
        videos=cfg.videos,
        video_dir=policy / "videos",
        progress=progress,
        workers=cfg.eval_workers,
    )
    write_result(result, path)
    return result


def reproduce(
    cfg: ReproduceConfig,
    out: str | Path,
    data: str | Path | None = None,
    progress: bool = True,
    command: str | None = None,
) -> dict:
    """Run (or resume) the whole experiment in ``out``; returns the results document.
    ``command`` (the CLI's command line) is recorded in ``RUN/commands.txt``."""
    run = Path(out)
    run.mkdir(parents=True, exist_ok=True)
    cfg.save(run / "reproduce.json")
    record_command(run, command)
    clock = StageTimes(run / "timings.json")
    with clock.stage("data"):
        data_dir = stage_data(cfg, run, Path(data) if data else None, progress)
    # A resumed invocation that runs only some demonstrators or modes keeps the others' entries.
    manifest = Manifest.load(run / "manifest.json") if (run / "manifest.json").is_file() else Manifest()
    manifest.data, manifest.path = str(data_dir), None
    for demo in cfg.demonstrators:
        with clock.stage(f"encoder/{demo}"):
            encoder = stage_encoder(cfg, run, data_dir, demo, progress)
            encoders = {mode: mode_encoder(encoder, data_dir, demo, mode, progress) for mode in cfg.modes}
        with clock.stage(f"store/{demo}"):
            store = stage_store(run, data_dir, encoder, demo)
        manifest.encoders[demo] = str(encoder)
        manifest.stores[demo] = str(store)
        with clock.stage(f"policies/{demo}"):
            policies = train_policies(cfg, run, data_dir, encoders, store, demo, progress)
        manifest.policies[demo] = {mode: str(policies[mode, 0]) for mode in cfg.modes}
        views = {mode: str(enc) for mode, enc in encoders.items() if enc != encoder}
        if views:
            manifest.policy_encoders[demo] = views
        manifest.save(run / "manifest.json")
        with clock.stage(f"eval/{demo}"):
            for (mode, seed), policy in policies.items():
                for prompts_of in (demo, "robot") if mode in cfg.robot_eval_modes else (demo,):
                    stage_eval(
                        cfg,
                        run,
                        data_dir,
                        encoders[mode],
                        policy,
                        demo,
                        mode,
                        prompts_of,
                        progress,
                        seed=seed,
                    )
    timing = {
        "wall_time_s": clock.wall_time_s,  # the whole run, summed over resumed invocations
        "stage_seconds": dict(clock.stages),
        "invocations": len(clock.invocations),
    }
    document = write_results(run, cfg.preset, cfg.to_dict(), timing)
    log(f"done: {run / 'results.json'}")
    return document


def report_from_disk(out: str | Path, command: str | None = None) -> dict:
    """Rewrite a run's results.json, REPORT.md and results.png from the evaluations it holds,
    training and evaluating nothing (e.g. to see a multi-seed run that is not finished)."""
    run = Path(out)
    if not any((run / "eval").glob("*/*.json")):
        raise FileNotFoundError(f"{run} holds no evaluations (RUN/eval/<demo>/<mode>.json)")
    record_command(run, command)
    cfg = ReproduceConfig.load(run / "reproduce.json")
    stages, invocations = recorded_times(run / "timings.json")
    timing = {
        "wall_time_s": round(sum(invocations), 2),
        "stage_seconds": stages,
        "invocations": len(invocations),
    }
    document = write_results(run, cfg.preset, cfg.to_dict(), timing)
    log(f"done: {run / 'results.json'}")
    return document
