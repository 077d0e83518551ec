"""The reproduction report's check of the paper's claims, on hand-made results."""

from __future__ import annotations

from training.report import check_targets, targets_table


def _results(recalls: dict[str, dict[str, float]]) -> dict:
    return {
        demo: {mode: {"task_recall": r, "task_imprecision": 0.0, "trials": 100} for mode, r in modes.items()}
        for demo, modes in recalls.items()
    }


PAPER_LIKE = {
    "sphere-easy": {"xskill": 0.60, "rhyme-tcc": 0.55, "rhyme-ot": 0.70, "oracle": 0.75},
    "sphere-medium": {"xskill": 0.40, "rhyme-tcc": 0.40, "rhyme-ot": 0.60, "oracle": 0.70},
    "sphere-hard": {"xskill": 0.01, "rhyme-tcc": 0.30, "rhyme-ot": 0.53, "oracle": 0.60},
}


def test_paper_like_results_meet_every_target():
    robot = _results({"sphere-easy": {"xskill": 0.9}})
    targets = check_targets(_results(PAPER_LIKE), robot)
    assert [t["met"] for t in targets] == [True] * 10
    assert "| RHyME-OT task recall on sphere-hard >= 53% | rhyme-ot 53% | yes |" in targets_table(targets)


def test_each_broken_claim_is_reported():
    recalls = {d: dict(m) for d, m in PAPER_LIKE.items()}
    recalls["sphere-easy"]["rhyme-tcc"] = 0.70  # ties RHyME-OT: not strictly above
    recalls["sphere-medium"]["xskill"] = 0.90  # beats RHyME-OT and narrows nothing else
    recalls["sphere-hard"]["rhyme-ot"] = 0.50
    recalls["sphere-hard"]["xskill"] = 0.45  # gap 0.05 < sphere-easy's 0.10
    met = {
        t["target"]: t["met"]
        for t in check_targets(_results(recalls), _results({"sphere-easy": {"xskill": 0.5}}))
    }
    assert met["sphere-easy: RHyME-OT > RHyME-TCC"] is False
    assert met["sphere-easy: OraclePairing >= RHyME-OT"] is True
    assert met["sphere-medium: RHyME-OT > RHyME-TCC"] is True
    assert met["RHyME-OT > XSkill on every demonstrator"] is False
    assert met["the RHyME-OT - XSkill gap is widest on sphere-hard"] is False
    assert met["RHyME-OT task recall on sphere-hard >= 53%"] is False
    assert met["sphere-easy/xskill with robot prompts: task recall >= 80%"] is False


def test_missing_results_are_not_measured_rather_than_failed():
    partial = _results({"sphere-easy": PAPER_LIKE["sphere-easy"], "sphere-hard": {"xskill": 0.1}})
    met = {t["target"]: t["met"] for t in check_targets(partial)}
    assert met["sphere-easy: RHyME-OT > RHyME-TCC"] is True
    assert met["sphere-hard: OraclePairing >= RHyME-OT"] is None
    assert met["RHyME-OT task recall on sphere-hard >= 53%"] is None
    assert "not measured" in targets_table(check_targets(partial))


def test_write_report_renders_table_and_chart_with_error_bars(tmp_path):
    from PIL import Image

    from training.report import write_report

    results = _results(PAPER_LIKE)
    results["sphere-easy"]["rhyme-ot"]["diagnostics"] = {
        "task_recall_stderr": 0.05,
        "first_task_attempted": 0.4,
    }
    doc = {"preset": "tiny", "results": results, "robot_prompts": _results({"sphere-easy": {"xskill": 0.9}})}
    write_report(doc, tmp_path / "REPORT.md", tmp_path / "results.png")
    text = (tmp_path / "REPORT.md").read_text()
    assert "| sphere-hard |" in text and "Sanity check" in text
    with Image.open(tmp_path / "results.png") as img:
        assert img.size[0] > 500 and img.size[1] > 200


def _with_seed_se(results: dict, se: float) -> dict:
    return {d: {m: {**r, "task_recall_seed_stderr": se} for m, r in ms.items()} for d, ms in results.items()}


def test_a_claim_is_decided_only_by_differences_beyond_two_seed_standard_errors():
    """OT - TCC on sphere-hard is 0.23: decided at SE 0.05 per cell (margin 3.3), not at 0.10
    (margin 1.6); a cell of one seed decides nothing, whatever its trials say."""
    by_target = lambda ts: {t["target"]: t for t in ts}  # noqa: E731
    tight = by_target(check_targets(_with_seed_se(_results(PAPER_LIKE), 0.05)))
    hard = tight["sphere-hard: RHyME-OT > RHyME-TCC"]
    assert hard["met"] and hard["decided"] and hard["margins"] == [3.25]
    # 0.53 - 0.53 = 0: met (>=), but not decided either way
    assert tight["RHyME-OT task recall on sphere-hard >= 53%"]["decided"] is False
    # the hard gap (0.52) beats easy's (0.10) and medium's (0.20) by > 2 SE of the 4 cells
    assert tight["the RHyME-OT - XSkill gap is widest on sphere-hard"]["decided"] is True

    loose = by_target(check_targets(_with_seed_se(_results(PAPER_LIKE), 0.10)))
    assert loose["sphere-hard: RHyME-OT > RHyME-TCC"]["decided"] is False
    assert "no: within 2 SE (+1.6)" in targets_table(list(loose.values()))

    # a failing part decides a conjunction on its own: medium XSkill far above RHyME-OT
    recalls = {d: dict(m) for d, m in PAPER_LIKE.items()}
    recalls["sphere-medium"]["xskill"] = 0.95
    broken = by_target(check_targets(_with_seed_se(_results(recalls), 0.05)))
    everywhere = broken["RHyME-OT > XSkill on every demonstrator"]
    assert everywhere["met"] is False and everywhere["decided"] is True

    one_seed = by_target(check_targets(_results(PAPER_LIKE)))
    assert one_seed["sphere-hard: RHyME-OT > RHyME-TCC"]["decided"] is None
    assert "- (needs 2+ seeds per cell)" in targets_table(list(one_seed.values()))
