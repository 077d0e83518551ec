"""Dataset generation: plan every episode from (preset, seed, holdout), render them in
parallel, skip what a previous run finished.

Each planned *unit* is one episode group (a robot unit also writes its sphere-easy
pair, which replays the same states). A unit depends only on its own seed, so the
dataset is the same whatever the number of workers or interruptions.
"""

from __future__ import annotations

import functools
import json
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import zarr
from tqdm import tqdm

from rhyme_data.dataset import (
    CARD,
    GENERATOR_VERSION,
    STORE,
    KitchenDataset,
    group_path,
    is_complete,
    write_episode,
)
from sim.compositions import (
    CANONICAL_ORDER,
    Composition,
    parse_holdout,
    short_compositions,
    training_compositions,
)
from sim.constants import CONTROL_HZ, DEMONSTRATORS
from sim.demonstrators import SPHERE_DEMONSTRATORS, pair_steps, single_steps
from sim.presets import DART_CHUNK, DatasetPreset, get_preset
from sim.tasks import TASKS

EVAL_DEMONSTRATORS = DEMONSTRATORS  # eval prompts: the robot and every sphere
CAMERA = "overview"
EXPERT_RETRIES = 6  # seeds tried before a robot unit gives up


@dataclass(frozen=True)
class Unit:
    kind: str  # robot | paired | play | eval
    index: int
    demonstrator: str | None
    tasks: tuple[str, ...]
    seed: int
    precomplete: tuple[str, ...] = ()
    noise_sigma: float = 0.0  # robot units: DART execution noise (0 = the clean expert)
    pair: bool = True  # robot units: also render the sphere-easy pair

    @property
    def paths(self) -> list[str]:
        if self.kind == "robot":
            pair = [group_path("paired", self.index, "sphere-easy")] if self.pair else []
            return [group_path("robot", self.index), *pair]
        return [group_path(self.kind, self.index, self.demonstrator)]

    @property
    def steps(self) -> list[list[str]]:
        return pair_steps(self.tasks) if self.demonstrator == "sphere-hard" else single_steps(self.tasks)


@dataclass
class Plan:
    preset: DatasetPreset
    seed: int
    holdout: list[Composition]
    units: list[Unit] = field(default_factory=list)


def _seed(base: int, kind: int, index: int) -> int:
    return int(np.random.SeedSequence([base, kind, index]).generate_state(1)[0])


def make_plan(preset: DatasetPreset, seed: int, holdout: list[Composition]) -> Plan:
    train = training_compositions(holdout)
    rng = np.random.default_rng([seed, 7])
    plan = Plan(preset, seed, holdout)
    robot_comps = [train[i] for i in rng.integers(len(train), size=preset.robot_episodes)]
    # Its own stream, so the noisy share changes nothing else in the plan.
    noisy = set(
        np.random.default_rng([seed, 8])
        .choice(preset.robot_episodes, size=preset.noisy_episodes, replace=False)
        .tolist()
    )
    # Short episodes after the 4-task ones, from their own stream: the rest of the plan is the
    # same with or without them.
    short_rng = np.random.default_rng([seed, 9])
    short = short_compositions(preset.short_episodes, short_rng, holdout)
    noisy |= {preset.robot_episodes + j for j in range(len(short)) if short_rng.random() < preset.noisy_share}
    robot_comps = robot_comps + short
    pair = preset.robot_pairs and "sphere-easy" in preset.demonstrators
    for i, comp in enumerate(robot_comps):
        sigma = preset.noise_sigma if i in noisy else 0.0
        plan.units.append(Unit("robot", i, None, comp, _seed(seed, 0, i), noise_sigma=sigma, pair=pair))
    # Every stream below is drawn for all demonstrators, so leaving one out changes nothing else.
    for d_i, demo in enumerate(("sphere-medium", "sphere-hard")):
        if demo not in preset.demonstrators:
            continue
        for i, comp in enumerate(robot_comps):
            plan.units.append(Unit("paired", i, demo, comp, _seed(seed, 10 + d_i, i)))
    pairs = [(a, b) for i, a in enumerate(CANONICAL_ORDER) for b in CANONICAL_ORDER[i + 1 :]]
    for d_i, demo in enumerate(SPHERE_DEMONSTRATORS):
        order = rng.permutation(len(pairs) if demo == "sphere-hard" else len(CANONICAL_ORDER))
        for j in range(preset.play_clips):
            k = int(order[j % len(order)])
            tasks = pairs[k] if demo == "sphere-hard" else (CANONICAL_ORDER[k],)
            first = CANONICAL_ORDER.index(tasks[0])
            before = list(CANONICAL_ORDER[:first])
            n_pre = int(rng.integers(0, min(2, len(before)) + 1))
            pre = tuple(
                sorted(rng.choice(before, size=n_pre, replace=False).tolist(), key=CANONICAL_ORDER.index)
            )
            if demo in preset.demonstrators:
                plan.units.append(Unit("play", j, demo, tuple(tasks), _seed(seed, 20 + d_i, j), pre))
    for d_i, demo in enumerate(EVAL_DEMONSTRATORS):
        if demo != "robot" and demo not in preset.demonstrators:
            continue
        for k in range(preset.eval_prompts):
            comp = holdout[k % len(holdout)]
            plan.units.append(Unit("eval", k, demo, tuple(comp), _seed(seed, 30 + d_i, k)))
    return plan


# -- per-process workers -------------------------------------------------------------------------
@functools.lru_cache(maxsize=2)
def _worker_state(image_size: int):
    """This process's env, renderer and scratch state (built once: GL contexts are costly)."""
    import mujoco

    from sim.env import FrankaKitchenEnv
    from sim.render import KitchenRenderer

    env = FrankaKitchenEnv(init_noise=True)
    return env, KitchenRenderer(env.model, image_size, image_size), mujoco.MjData(env.model)


def apply_complete(qpos: np.ndarray, tasks) -> np.ndarray:
    """Set the objects of ``tasks`` to their goal states (a scene in which they are done)."""
    q = qpos.copy()
    for t in tasks:
        goal = np.asarray(TASKS[t].goal, dtype=float)
        if t == "kettle":
            goal = goal.copy()
            goal[3:] /= np.linalg.norm(goal[3:])
        q[list(TASKS[t].indices)] = goal
    return q


def render_states(states, agents, show_robot: bool, image_size: int, camera: str = CAMERA) -> np.ndarray:
    import mujoco

    env, renderer, d = _worker_state(image_size)
    frames = np.empty((len(states), image_size, image_size, 3), dtype=np.uint8)
    for t, q in enumerate(states):
        d.qpos[:] = q
        d.mocap_pos[:] = agents[t]
        mujoco.mj_kinematics(env.model, d)
        mujoco.mj_camlight(env.model, d)  # cameras and lights follow the bodies
        frames[t] = renderer.render(d, camera=camera, show_robot=show_robot, show_agents=not show_robot)
    return frames


def _robot_run(unit: Unit, image_size: int, noise_chunk: int):
    """Physics: the expert does ``unit.tasks`` from a (possibly pre-completed) start. Retries seeds."""
    from sim.demonstrators import pad_center
    from sim.expert import ChunkNoise, ScriptedExpert
    from sim.tasks import is_complete as task_done

    env, _, _ = _worker_state(image_size)
    for attempt in range(EXPERT_RETRIES):
        seed = unit.seed + attempt
        env.reset(seed=seed)
        if unit.precomplete:
            env.set_state(apply_complete(env.data.qpos, unit.precomplete))
            env.settle()
        expert = ScriptedExpert(env, seed=seed)
        pads = [pad_center(env.model, env.data).copy()]

        def record_pad(e, pads=pads):
            pads.append(pad_center(e.model, e.data).copy())

        noise = ChunkNoise(unit.noise_sigma, noise_chunk, seed=seed) if unit.noise_sigma > 0 else None
        ep = expert.run(list(unit.tasks), on_step=record_pad, noise=noise)
        if ep.success and all(task_done(env.data.qpos, t) for t in unit.tasks):
            states = np.asarray(ep.observations[:-1], dtype=np.float32)
            return ep, states, np.asarray(pads[:-1], dtype=np.float32), seed
    raise RuntimeError(f"expert failed {unit.tasks} for {EXPERT_RETRIES} seeds from {unit.seed}")


def run_unit(unit: Unit, out: str, image_size: int, noise_chunk: int = DART_CHUNK) -> int:
    """Generate and write one unit; returns the number of frames written."""
    from sim.assets import HIDDEN_AGENT_POS

    root = zarr.open_group(str(Path(out) / STORE), mode="a")
    if unit.kind == "robot" or unit.demonstrator in ("robot", "sphere-easy"):
        ep, states, pads, seed = _robot_run(unit, image_size, noise_chunk)
        segments = [[s.task, s.start, s.end] for s in ep.segments]
        agents = np.tile(HIDDEN_AGENT_POS, (len(states), 2, 1)).astype(np.float32)
        sphere = agents.copy()
        sphere[:, 0] = pads
        attrs = {
            "tasks": list(unit.tasks),
            "segments": segments,
            "seed": seed,
            "precomplete": list(unit.precomplete),
        }
        n = 0
        robot_attrs = attrs
        if unit.kind == "robot":
            robot_attrs = {**attrs, "noise_sigma": unit.noise_sigma}
        if unit.kind == "robot" or unit.demonstrator == "robot":
            frames = render_states(states, agents, True, image_size)
            path = unit.paths[0]
            write_episode(
                root,
                path,
                {
                    "frames": frames,
                    "states": states,
                    "actions": np.asarray(ep.actions, dtype=np.float32),
                    "ee": pads,
                    **(
                        {"action_noise": np.asarray(ep.noise, dtype=np.float32)}
                        if unit.kind == "robot"
                        else {}
                    ),
                },
                robot_attrs,
            )
            n += len(frames)
        if (unit.kind == "robot" and unit.pair) or unit.demonstrator == "sphere-easy":
            frames = render_states(states, sphere, False, image_size)
            path = unit.paths[-1]
            write_episode(root, path, {"frames": frames, "states": states, "agents": sphere}, attrs)
            n += len(frames)
        return n
    # kinematic sphere demonstrators
    from sim.demonstrators import SphereScripter

    env, _, _ = _worker_state(image_size)
    env.reset(seed=unit.seed)
    start = apply_complete(env.data.qpos, unit.precomplete)
    demo = SphereScripter(env.model, np.random.default_rng(unit.seed)).demonstrate(unit.steps, start)
    states = np.asarray(demo.qpos, dtype=np.float32)
    agents = np.asarray(demo.agents, dtype=np.float32)
    frames = render_states(states, agents, False, image_size)
    attrs = {
        "tasks": list(unit.tasks),
        "segments": [list(s) for s in demo.segments],
        "seed": unit.seed,
        "precomplete": list(unit.precomplete),
    }
    write_episode(root, unit.paths[0], {"frames": frames, "states": states, "agents": agents}, attrs)
    return len(frames)


def _run_unit_entry(args) -> tuple[Unit, int]:
    unit, out, image_size, noise_chunk = args
    return unit, run_unit(unit, out, image_size, noise_chunk)


# -- driver --------------------------------------------------------------------------------------
def _card_preset(card: dict) -> DatasetPreset | None:
    """The preset a dataset card records (a field added since then takes its default)."""
    try:
        return DatasetPreset.from_dict(card["preset"])
    except (KeyError, TypeError, ValueError):
        return None


def generate(
    preset: str,
    out: str | Path,
    workers: int = 1,
    seed: int = 0,
    holdout: str | None = None,
    progress: bool = True,
    noisy_share: float | None = None,
    noise_sigma: float | None = None,
    demonstrators: tuple[str, ...] | None = None,
    image_size: int | None = None,
) -> dict:
    """Generate (or finish generating) a dataset; returns its summary.

    ``noisy_share`` / ``noise_sigma`` override the preset's DART episodes (docs/DATASETS.md);
    ``demonstrators`` keeps only those sphere demonstrators (every episode that remains is the
    one the full preset would hold, since each demonstrator draws from its own streams);
    ``image_size`` renders the same episodes at another size.
    """
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    cfg = get_preset(
        preset,
        noisy_share=noisy_share,
        noise_sigma=noise_sigma,
        demonstrators=tuple(demonstrators) if demonstrators else None,
        image_size=image_size,
    )
    plan = make_plan(cfg, seed, parse_holdout(holdout))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    card_path = out / CARD
    card = {
        "generator_version": GENERATOR_VERSION,
        "preset": cfg.to_dict(),
        "seed": seed,
        "holdout": [list(c) for c in plan.holdout],
        "tasks": list(CANONICAL_ORDER),
        "demonstrators": list(cfg.demonstrators),
        "eval_demonstrators": [d for d in EVAL_DEMONSTRATORS if d == "robot" or d in cfg.demonstrators],
        "image_size": cfg.image_size,
        "camera": CAMERA,
        "control_hz": CONTROL_HZ,
        "format": "docs/DATASETS.md",
        "noisy_episodes": [u.index for u in plan.units if u.kind == "robot" and u.noise_sigma > 0],
    }
    if card_path.is_file():
        old = json.loads(card_path.read_text())
        for key in ("preset", "seed", "holdout", "generator_version"):
            same = _card_preset(old) == cfg if key == "preset" else old.get(key) == card[key]
            if not same:
                raise ValueError(
                    f"{out} holds a dataset with another {key} ({old.get(key)!r}); use a new --out or delete it"
                )
    card["status"] = "incomplete"
    card_path.write_text(json.dumps(card, indent=2))
    root = zarr.open_group(str(out / STORE), mode="a")
    for split in ("robot", "play", "paired", "eval"):
        root.require_group(split)
    # Robot episodes, eval prompts and play clips before the pairs: training an encoder or a
    # policy reads no pairs, so a partly generated dataset is already useful for those.
    order = {"robot": 0, "eval": 1, "play": 2, "paired": 3}
    todo = sorted(
        (u for u in plan.units if not all(is_complete(root, p) for p in u.paths)), key=lambda u: order[u.kind]
    )
    t0 = time.time()
    bar = tqdm(
        total=len(plan.units),
        initial=len(plan.units) - len(todo),
        disable=not progress,
        desc=f"data {preset}",
        unit="ep",
    )
    frames = 0
    if workers == 1:
        for u in todo:
            frames += run_unit(u, str(out), cfg.image_size, cfg.noise_chunk)
            bar.update()
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            futures = [
                pool.submit(_run_unit_entry, (u, str(out), cfg.image_size, cfg.noise_chunk)) for u in todo
            ]
            for fut in as_completed(futures):
                frames += fut.result()[1]
                bar.update()
    bar.close()
    card["status"] = "complete"
    card["generated_seconds"] = round(time.time() - t0, 1)
    card["counts"] = KitchenDataset(out).summary()
    card_path.write_text(json.dumps(card, indent=2))
    return card["counts"]
