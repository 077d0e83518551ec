"""The tiny dataset: generated, read back with plain zarr, deterministic, resumable."""

import json

import numpy as np
import pytest
import zarr

from sim.compositions import adjacent_pairs, parse_holdout, training_compositions
from sim.generate import make_plan, run_unit
from sim.presets import get_preset
from sim.tasks import completed_tasks


def test_plain_zarr_read_back(tiny_dataset):
    card = json.loads((tiny_dataset / "card.json").read_text())
    assert card["status"] == "complete" and card["image_size"] == 64
    root = zarr.open_group(str(tiny_dataset / "data.zarr"), mode="r")
    eps = sorted(root["robot"].group_keys())
    assert len(eps) == get_preset("tiny").robot_episodes
    ep = root["robot"][eps[0]]
    frames, states, actions = ep["frames"], ep["states"], ep["actions"]
    assert frames.dtype == np.uint8 and frames.shape[1:] == (64, 64, 3)
    assert states.shape == (frames.shape[0], 30) and actions.shape == (frames.shape[0], 9)
    tasks, segments = ep.attrs["tasks"], ep.attrs["segments"]
    assert len(tasks) == 4 and [s[0] for s in segments] == tasks and ep.attrs["complete"]
    # the robot episode's tasks are done by its last state
    assert set(tasks) <= set(completed_tasks(states[-1]))
    assert frames[0].std() > 10  # rendered, not blank


def test_every_split_and_demonstrator_present(tiny_dataset):
    root = zarr.open_group(str(tiny_dataset / "data.zarr"), mode="r")
    for demo in ("sphere-easy", "sphere-medium", "sphere-hard"):
        clips = list(root[f"play/{demo}"].group_keys())
        assert len(clips) == get_preset("tiny").play_clips
        clip = root[f"play/{demo}/{clips[0]}"]
        assert clip["frames"].shape[0] == clip["states"].shape[0] == clip["agents"].shape[0]
        n_tasks = len(clip.attrs["tasks"])
        assert n_tasks == (2 if demo == "sphere-hard" else 1)
        assert len(list(root[f"paired/{demo}"].group_keys())) == get_preset("tiny").robot_episodes
    for demo in ("robot", "sphere-easy", "sphere-medium", "sphere-hard"):
        assert len(list(root[f"eval/{demo}"].group_keys())) == get_preset("tiny").eval_prompts


def test_sphere_easy_pair_replays_the_robot_states(tiny_dataset):
    root = zarr.open_group(str(tiny_dataset / "data.zarr"), mode="r")
    robot, easy = root["robot/ep_000000"], root["paired/sphere-easy/ep_000000"]
    np.testing.assert_array_equal(robot["states"][:], easy["states"][:])
    assert not np.array_equal(robot["frames"][:], easy["frames"][:])


def test_eval_compositions_are_held_out_but_their_pairs_are_trained(tiny_dataset):
    card = json.loads((tiny_dataset / "card.json").read_text())
    holdout = [tuple(c) for c in card["holdout"]]
    root = zarr.open_group(str(tiny_dataset / "data.zarr"), mode="r")
    for name in root["robot"].group_keys():
        assert tuple(root["robot"][name].attrs["tasks"]) not in holdout
    for demo in ("robot", "sphere-hard"):
        for name in root[f"eval/{demo}"].group_keys():
            assert tuple(root[f"eval/{demo}"][name].attrs["tasks"]) in holdout
    pairs = set().union(*(adjacent_pairs(c) for c in training_compositions(holdout)))
    for c in holdout:
        assert adjacent_pairs(c) <= pairs


def test_units_are_deterministic(tiny_dataset, tmp_path):
    card = json.loads((tiny_dataset / "card.json").read_text())
    plan = make_plan(get_preset("tiny"), card["seed"], [tuple(c) for c in card["holdout"]])
    unit = next(u for u in plan.units if u.kind == "play" and u.demonstrator == "sphere-medium")
    run_unit(unit, str(tmp_path), 64)
    a = zarr.open_group(str(tmp_path / "data.zarr"), mode="r")[unit.paths[0]]
    b = zarr.open_group(str(tiny_dataset / "data.zarr"), mode="r")[unit.paths[0]]
    for name in ("frames", "states", "agents"):
        np.testing.assert_array_equal(a[name][:], b[name][:])


def test_rerun_resumes_and_redoes_only_unfinished(tiny_dataset):
    from sim.generate import generate

    root = zarr.open_group(str(tiny_dataset / "data.zarr"), mode="a")
    root["play/sphere-hard/clip_000001"].attrs["complete"] = False  # as if interrupted
    before = root["play/sphere-medium/clip_000000/frames"][:]
    summary = generate("tiny", tiny_dataset, workers=1, seed=0, progress=False)
    assert summary["play"]["sphere-hard"]["clips"] == get_preset("tiny").play_clips
    root = zarr.open_group(str(tiny_dataset / "data.zarr"), mode="r")
    assert root["play/sphere-hard/clip_000001"].attrs["complete"]
    np.testing.assert_array_equal(before, root["play/sphere-medium/clip_000000/frames"][:])


def test_rerun_with_other_settings_is_refused(tiny_dataset):
    from sim.generate import generate

    with pytest.raises(ValueError, match="another seed"):
        generate("tiny", tiny_dataset, seed=5, progress=False)


def test_holdout_parsing_and_validation():
    assert parse_holdout(None)[0] == ("microwave", "kettle", "light switch", "slide cabinet")
    assert parse_holdout("kettle,microwave") == [("kettle", "microwave")]
    with pytest.raises(ValueError, match="unknown task"):
        parse_holdout("kettle,toaster")
    with pytest.raises(ValueError, match="adjacent pairs"):
        training_compositions([("hinge cabinet", "microwave", "kettle", "light switch")])


def test_noisy_robot_episodes_record_clean_actions_and_their_noise(tiny_dataset):
    """DART episodes: listed in the card, marked per episode, executed = actions + action_noise."""
    card = json.loads((tiny_dataset / "card.json").read_text())
    preset = get_preset("tiny")
    assert len(card["noisy_episodes"]) == preset.noisy_episodes == 1
    root = zarr.open_group(str(tiny_dataset / "data.zarr"), mode="r")
    for name in sorted(root["robot"].group_keys()):
        ep = root["robot"][name]
        noise = ep["action_noise"][:]
        assert noise.shape == ep["actions"].shape
        if int(name.split("_")[1]) in card["noisy_episodes"]:
            assert ep.attrs["noise_sigma"] == preset.noise_sigma
            arm = noise[:, :7]
            assert 0.5 * preset.noise_sigma < arm.std() < 2 * preset.noise_sigma
            assert np.all(noise[:, 7:] == 0)  # the fingers are never perturbed
            # one offset per 8-step chunk (the env clips at the joint limits, rarely)
            chunks = arm[: len(arm) // 8 * 8].reshape(-1, 8, 7)
            assert np.mean(np.all(np.isclose(chunks, chunks[:, :1]), axis=(1, 2))) > 0.9
        else:
            assert ep.attrs["noise_sigma"] == 0.0 and not noise.any()
    # demonstrator data stays clean: no noise arrays outside robot/
    assert "action_noise" not in root["eval/robot/prompt_000000"]


def test_noise_options_out_of_range_are_refused(tmp_path):
    from sim.generate import generate

    for kwargs, message in (
        ({"noisy_share": 1.5}, "noisy share"),
        ({"noisy_share": -0.1}, "noisy share"),
        ({"noise_sigma": 0.5}, "noise sigma"),
        ({"noise_sigma": 0.0}, "noise sigma"),
    ):
        with pytest.raises(ValueError, match=message):
            generate("tiny", tmp_path / "x", progress=False, **kwargs)


def test_short_episodes_start_every_task_from_the_standard_start():
    """The short robot episodes come after the 4-task ones and change nothing else in the plan."""
    from sim.compositions import CANONICAL_ORDER, runs_of, short_compositions

    holdout = parse_holdout(None)
    comps = short_compositions(21, np.random.default_rng(0), holdout)
    assert [c[0] for c in comps] == list(CANONICAL_ORDER) * 3
    for c in comps:
        assert 1 <= len(c) <= 3
        assert list(c) == sorted(c, key=CANONICAL_ORDER.index)  # canonical order
        assert not any(len(c) >= 3 and c in runs_of(h, len(c)) for h in holdout)
    preset = get_preset("small")
    with_short = make_plan(preset, 0, holdout).units
    without = {
        (u.kind, u.index, u.demonstrator): u
        for u in make_plan(preset.replace(short_episodes=0), 0, holdout).units
    }
    assert all(without.get((u.kind, u.index, u.demonstrator), u) == u for u in with_short)
    extra = [u for u in with_short if (u.kind, u.index, u.demonstrator) not in without]
    robots = [u for u in extra if u.kind == "robot"]
    assert len(robots) == preset.short_episodes and min(u.index for u in robots) == preset.robot_episodes
    # every short robot episode has its sphere-medium and sphere-hard pair
    assert len([u for u in extra if u.kind == "paired"]) == 2 * preset.short_episodes


def test_a_demonstrator_subset_leaves_the_rest_of_the_plan_unchanged():
    """The demo preset's plan: one demonstrator and no robot pairs, every other unit as before."""
    holdout = parse_holdout(None)
    full = {(u.kind, u.index, u.demonstrator): u for u in make_plan(get_preset("small"), 0, holdout).units}
    subset = make_plan(get_preset("small", demonstrators=("sphere-easy",), robot_pairs=False), 0, holdout)
    kinds = {(u.kind, u.demonstrator) for u in subset.units}
    assert kinds == {("robot", None), ("play", "sphere-easy"), ("eval", "robot"), ("eval", "sphere-easy")}
    for u in subset.units:
        twin = full[(u.kind, u.index, u.demonstrator)]
        assert u.seed == twin.seed and u.tasks == twin.tasks and u.precomplete == twin.precomplete
        if u.kind == "robot":
            assert u.paths == twin.paths[:1] and len(twin.paths) == 2  # no sphere-easy pair
    with pytest.raises(ValueError, match="demonstrators must be some of"):
        get_preset("small", demonstrators=("sphere-huge",))


def test_a_card_from_before_a_preset_field_still_resumes(tiny_dataset):
    """A card written before ``demonstrators`` / ``robot_pairs`` existed reads as their defaults."""
    from sim.generate import _card_preset

    card = json.loads((tiny_dataset / "card.json").read_text())
    old = {k: v for k, v in card["preset"].items() if k not in ("demonstrators", "robot_pairs")}
    assert _card_preset({**card, "preset": old}) == get_preset("tiny")
    assert _card_preset({**card, "preset": {**old, "robot_pairs": False}}) != get_preset("tiny")
    assert _card_preset({}) is None


def test_a_dataset_of_some_demonstrators_holds_the_full_presets_episodes_of_them(tmp_path):
    """``--demonstrator sphere-hard``: every unit is the full preset's (same seed, same tasks);
    nothing of the others, and the robot episodes render no sphere-easy pair."""
    from sim.generate import generate, make_plan
    from sim.presets import get_preset

    holdout = parse_holdout(None)
    full = make_plan(get_preset("small"), 0, holdout).units
    hard = make_plan(get_preset("small", demonstrators=("sphere-hard",)), 0, holdout).units
    assert {u.demonstrator for u in hard} == {None, "sphere-hard", "robot"}
    key = lambda u: (u.kind, u.index, u.demonstrator, u.tasks, u.seed, u.precomplete, u.noise_sigma)  # noqa: E731
    assert {key(u) for u in hard} == {
        key(u) for u in full if u.demonstrator in (None, "sphere-hard", "robot")
    }
    assert not any(u.pair for u in hard if u.kind == "robot")
    with pytest.raises(ValueError, match="demonstrators must be some of"):
        generate("tiny", tmp_path / "x", progress=False, demonstrators=("sphere-giant",))
