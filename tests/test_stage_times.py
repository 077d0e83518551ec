import json
import time

from training.stage_times import StageTimes


def test_stages_and_invocations_sum_over_resumes(tmp_path):
    path = tmp_path / "timings.json"
    first = StageTimes(path)
    with first.stage("a"):
        time.sleep(0.05)
    second = StageTimes(path)
    with second.stage("a"):
        time.sleep(0.05)
    doc = json.loads(path.read_text())
    assert doc["stages"]["a"] >= 0.1 and "running" not in doc
    assert len(doc["invocations_s"]) == 2 and second.wall_time_s >= doc["stages"]["a"]


def test_an_invocation_killed_mid_stage_keeps_its_time(tmp_path):
    """The heartbeat writes the running stage's time, so a kill that skips every ``finally``
    (SIGKILL) loses at most one beat, and the resumed invocation adds it to the stage."""
    path = tmp_path / "timings.json"
    killed = StageTimes(path, heartbeat_s=0.02)
    with killed.stage("done"):
        pass
    interrupted = killed.stage("policies")
    interrupted.__enter__()
    time.sleep(0.3)
    on_disk = json.loads(path.read_text())  # what a SIGKILL now would leave
    assert on_disk["running"]["stage"] == "policies" and on_disk["running"]["seconds"] >= 0.2
    assert on_disk["invocations_s"][-1] >= 0.2
    resumed = StageTimes(path)
    assert resumed.stages["policies"] == on_disk["running"]["seconds"]
    assert resumed.invocations[:-1] == on_disk["invocations_s"]
    assert resumed.wall_time_s >= 0.2
    interrupted.__exit__(None, None, None)  # stops the beat
