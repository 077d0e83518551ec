"""The scripted expert on seeds and compositions the tuning never used."""

import numpy as np
import pytest

from sim.expert import run_expert


@pytest.mark.parametrize(
    "task, seed",
    [
        ("microwave", 9001),
        ("kettle", 9002),
        ("light switch", 9003),
        ("hinge cabinet", 9004),
        ("bottom burner", 9005),
    ],
)
def test_single_task(task, seed):
    ep, final = run_expert([task], seed)
    assert ep.success and task in final


def test_four_task_sequence_from_where_the_last_ended():
    tasks = ["microwave", "bottom burner", "slide cabinet", "hinge cabinet"]
    ep, final = run_expert(tasks, 4242)
    assert [s.task for s in ep.segments] == tasks
    assert all(s.success for s in ep.segments)
    assert set(tasks) <= set(final)
    # segments tile the episode in order
    assert ep.segments[0].start == 0
    assert all(a.end == b.start for a, b in zip(ep.segments, ep.segments[1:], strict=False))
    assert ep.segments[-1].end == len(ep.actions)


def test_expert_is_deterministic_and_varies_by_seed():
    a, _ = run_expert(["top burner"], 5)
    b, _ = run_expert(["top burner"], 5)
    c, _ = run_expert(["top burner"], 6)
    np.testing.assert_array_equal(np.asarray(a.actions), np.asarray(b.actions))
    assert len(a.actions) != len(c.actions) or not np.allclose(np.asarray(a.actions), np.asarray(c.actions))


def test_recorded_actions_are_what_the_env_applies():
    from sim.assets import build_model

    low, high = build_model().actuator_ctrlrange.T
    ep, _ = run_expert(["slide cabinet"], 3)
    acts = np.asarray(ep.actions)
    assert acts.shape[1] == 9 and np.isfinite(acts).all()
    assert (acts >= low - 1e-12).all() and (acts <= high + 1e-12).all()


def test_chunk_noise_is_held_per_chunk_on_the_arm_only():
    from sim.expert import ChunkNoise

    noise = ChunkNoise(0.02, chunk=8, seed=0)
    offsets = np.stack([noise(t) for t in range(800)])
    assert np.all(offsets[:, 7:] == 0)
    chunks = offsets.reshape(100, 8, 9)
    assert np.all(chunks == chunks[:, :1])  # constant within a chunk
    assert np.all(np.any(chunks[1:, 0] != chunks[:-1, 0], axis=1))  # redrawn at each chunk
    assert abs(chunks[:, 0, :7].std() - 0.02) < 0.003
    with pytest.raises(ValueError, match="sigma"):
        ChunkNoise(0.5)
    with pytest.raises(ValueError, match="chunk"):
        ChunkNoise(0.02, chunk=0)


def test_noisy_expert_records_its_clean_command():
    """With DART noise the episode differs, but every recorded action is the expert's own."""
    from sim.env import FrankaKitchenEnv
    from sim.expert import ChunkNoise, ScriptedExpert

    env = FrankaKitchenEnv()
    env.reset(seed=11)
    ep = ScriptedExpert(env, seed=11).run(["slide cabinet"], noise=ChunkNoise(0.02, seed=1))
    clean, _ = run_expert(["slide cabinet"], 11)
    noise = np.asarray(ep.noise)
    assert noise[:, :7].std() > 0.01 and np.all(noise[:, 7:] == 0)
    assert not np.allclose(np.asarray(ep.observations[1:20]), np.asarray(clean.observations[1:20]))
    assert len(clean.noise) == len(clean.actions) and not np.any(clean.noise)
    env.close()


def test_a_task_after_the_hinge_cabinet_leaves_its_door_open():
    # The hand used to drag the open door's edge shut on its way to the next task.
    tasks = ["hinge cabinet", "top burner", "kettle"]
    ep, final = run_expert(tasks, 9101)
    assert all(s.success for s in ep.segments) and set(tasks) <= set(final)


def test_an_order_the_expert_cannot_do_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="open hinge-cabinet door stands in front of the slide"):
        run_expert(["hinge cabinet", "microwave", "slide cabinet"], 0)
