import numpy as np
import pytest

from sim.generate import apply_complete
from sim.tasks import (
    BONUS_THRESH,
    TASK_NAMES,
    TASKS,
    completed_tasks,
    moved_tasks,
    parse_tasks,
    task_distance,
)

# The model's keyframe (the standard start), objects untouched.
START = np.array(
    [0.16, -1.76, 1.84, -2.51, 0.36, 0.79, 1.55, 0.0, 0.0]
    + [0.0] * 14
    + [-0.269, 0.35, 1.62, 1.0, 0.0, 0.0, 0.0]
)


def test_start_state_completes_nothing():
    assert completed_tasks(START) == []


@pytest.mark.parametrize("task", TASK_NAMES)
def test_goal_state_completes_exactly_that_task(task):
    q = apply_complete(START, [task])
    assert completed_tasks(q) == [task]


def test_threshold_boundary_is_strict():
    t = TASKS["slide cabinet"]
    q = START.copy()
    q[t.indices[0]] = t.goal[0] - (BONUS_THRESH - 1e-3)
    assert completed_tasks(q) == ["slide cabinet"]
    q[t.indices[0]] = t.goal[0] - (BONUS_THRESH + 1e-3)
    assert completed_tasks(q) == []


def test_distance_uses_all_elements():
    q = apply_complete(START, ["kettle"])
    q[26:30] = [0.0, 0.0, 0.0, 1.0]  # right place, turned half around: not done
    assert task_distance(q, "kettle") > BONUS_THRESH


def test_moved_tasks_reports_disturbed_objects():
    q = START.copy()
    q[22] = -0.2  # microwave door ajar
    assert moved_tasks(q, START) == ["microwave"]


@pytest.mark.parametrize(
    "spec, message",
    [("", "no tasks"), ("kettle,oven", "unknown task"), ("kettle,kettle", "distinct")],
)
def test_parse_tasks_rejects_bad_input(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_tasks(spec)
