"""The reproduction report's check of the paper's claims, on hand-made results: orderings on
prompt-specific recall, exact match, the paper's recall target and the robot-prompt check."""

from __future__ import annotations

from training.claims import check_targets, targets_table


def _results(psr: dict[str, dict[str, float]], recall: float = 0.6, exact: dict | None = None) -> dict:
    """Cells with the given prompt-specific recall, a fixed task recall and (by default) an
    exact match that follows the prompt-specific recall."""
    return {
        demo: {
            mode: {
                "prompt_specific_recall": v,
                "task_recall": recall if not isinstance(recall, dict) else recall[demo][mode],
                "exact_match": (exact or {}).get(demo, {}).get(mode, max(0.0, v)),
                "task_imprecision": 0.0,
                "trials": 120,
            }
            for mode, v in modes.items()
        }
        for demo, modes in psr.items()
    }


PAPER_LIKE = {
    "sphere-easy": {"xskill": 0.20, "rhyme-tcc": 0.15, "rhyme-ot": 0.30, "oracle": 0.45},
    "sphere-medium": {"xskill": 0.10, "rhyme-tcc": 0.10, "rhyme-ot": 0.30, "oracle": 0.45},
    "sphere-hard": {"xskill": -0.05, "rhyme-tcc": 0.10, "rhyme-ot": 0.35, "oracle": 0.40},
}


def _robot(recall: float) -> dict:
    return {"sphere-easy": {"xskill": {"task_recall": recall, "task_imprecision": 0.0, "trials": 120}}}


def test_paper_like_results_meet_every_target():
    targets = check_targets(_results(PAPER_LIKE, recall=0.55), _robot(0.9))
    assert [t["met"] for t in targets] == [True] * 11
    table = targets_table(targets)
    assert "| RHyME-OT task recall on sphere-hard >= 53% | task recall | rhyme-ot 55.0% | yes |" in table
    assert "| sphere-hard: RHyME-OT > RHyME-TCC | prompt specific recall |" in table


def test_the_orderings_are_judged_on_prompt_specific_recall_not_on_recall():
    """Raw recall that favours RHyME-OT everywhere does not rescue an ordering its prompt-specific
    recall breaks, and raw recall below XSkill's does not break one it keeps."""
    psr = {d: dict(m) for d, m in PAPER_LIKE.items()}
    psr["sphere-easy"]["rhyme-tcc"] = 0.30  # ties RHyME-OT: not strictly above
    psr["sphere-medium"]["xskill"] = 0.40  # beats RHyME-OT's 0.30
    psr["sphere-hard"]["xskill"] = 0.30  # gap 0.05 < sphere-easy's 0.10
    recall = {d: {m: (0.9 if m == "rhyme-ot" else 0.5) for m in ms} for d, ms in psr.items()}
    recall["sphere-hard"]["rhyme-ot"] = 0.50
    met = {t["target"]: t["met"] for t in check_targets(_results(psr, recall), _robot(0.5))}
    assert met["sphere-easy: RHyME-OT > RHyME-TCC"] is False
    assert met["sphere-easy: OraclePairing >= RHyME-OT"] is True
    assert met["sphere-medium: RHyME-OT > RHyME-TCC"] is True
    assert met["RHyME-OT > XSkill on every demonstrator"] is False
    assert met["the RHyME-OT - XSkill gap is widest on sphere-hard"] is False
    assert met["RHyME-OT task recall on sphere-hard >= 53%"] is False
    assert met["sphere-easy/xskill with robot prompts: task recall >= 80%"] is False
    # recall low for RHyME-OT everywhere, yet its prompt-specific recall keeps the orderings
    low = {d: {m: (0.1 if m == "rhyme-ot" else 0.9) for m in ms} for d, ms in PAPER_LIKE.items()}
    kept = {t["target"]: t["met"] for t in check_targets(_results(PAPER_LIKE, low))}
    assert kept["RHyME-OT > XSkill on every demonstrator"] is True


def test_exact_match_has_its_own_claim():
    exact = {d: {"rhyme-ot": 0.10, "xskill": 0.20} for d in PAPER_LIKE}
    met = {t["target"]: t["met"] for t in check_targets(_results(PAPER_LIKE, exact=exact))}
    assert met["RHyME-OT > XSkill in exact match on every demonstrator"] is False
    assert met["RHyME-OT > XSkill on every demonstrator"] is True


def test_missing_results_are_not_measured_rather_than_failed():
    partial = _results({"sphere-easy": PAPER_LIKE["sphere-easy"], "sphere-hard": {"xskill": 0.1}})
    met = {t["target"]: t["met"] for t in check_targets(partial)}
    assert met["sphere-easy: RHyME-OT > RHyME-TCC"] is True
    assert met["sphere-hard: OraclePairing >= RHyME-OT"] is None
    assert met["RHyME-OT task recall on sphere-hard >= 53%"] is None
    assert "not measured" in targets_table(check_targets(partial))


def test_the_widest_gap_needs_another_demonstrator_to_be_widest_against():
    hard_only = _results({"sphere-hard": PAPER_LIKE["sphere-hard"]})
    widest = {t["target"]: t for t in check_targets(hard_only)}[
        "the RHyME-OT - XSkill gap is widest on sphere-hard"
    ]
    assert widest["met"] is None and widest["decided"] is None


def test_write_report_leads_with_prompt_following_and_draws_the_blind_ceiling(tmp_path):
    from PIL import Image

    from training.report import write_report

    results = _results(PAPER_LIKE)
    results["sphere-easy"]["rhyme-ot"]["null_prompt"] = {"task_recall": 0.31, "tasks_per_trial": 1.5}
    doc = {
        "preset": "tiny",
        "holdout": [["microwave", "kettle"], ["kettle", "light switch"]],
        "prompts_per_composition": {"microwave, kettle": 2, "kettle, light switch": 2},
        "blind_ceiling": {
            "task_recall": 0.75,
            "exact_match": 0.5,
            "task_recall_by": ["microwave", "kettle"],
            "exact_match_by": ["microwave", "kettle"],
        },
        "results": results,
        "robot_prompts": _robot(0.9),
    }
    write_report(doc, tmp_path / "REPORT.md", tmp_path / "results.png")
    text = (tmp_path / "REPORT.md").read_text()
    assert (
        text.index("Prompt-specific recall")
        < text.index("Exact match")
        < text.index("Task recall (the paper")
    )
    assert "| sphere-easy | 20.0% |" in text  # XSkill's prompt-specific recall leads the first table
    assert "31.0% / 1.50" in text  # the null-prompt control
    assert "exact match 50.0%" in text and "Sanity check" in text
    with Image.open(tmp_path / "results.png") as img:
        assert img.size[0] > 1000 and img.size[1] > 300


def _with_se(results: dict, se: float, over: str = "seed_stderr") -> dict:
    keys = ("prompt_specific_recall", "task_recall", "exact_match")
    return {
        d: {m: {**r, **{f"{k}_{over}": se for k in keys}} for m, r in ms.items()} for d, ms in results.items()
    }


def test_a_claim_is_decided_only_by_differences_beyond_two_standard_errors():
    """OT - TCC on sphere-hard is 0.25: decided at SE 0.04 per cell (margin 4.4), not at 0.10
    (1.8); with one seed per cell the trials' SE decides, and the table says which it was."""
    by_target = lambda ts: {t["target"]: t for t in ts}  # noqa: E731
    tight = by_target(check_targets(_with_se(_results(PAPER_LIKE, recall=0.53), 0.04)))
    hard = tight["sphere-hard: RHyME-OT > RHyME-TCC"]
    assert hard["met"] and hard["decided"] and hard["margins"] == [4.42] and hard["se_over"] == "seeds"
    # 0.53 - 0.53 = 0: met (>=), but not decided either way
    assert tight["RHyME-OT task recall on sphere-hard >= 53%"]["decided"] is False
    # the hard gap (0.40) beats easy's (0.10) and medium's (0.20) by > 2 SE of the 4 cells (0.08)
    assert tight["the RHyME-OT - XSkill gap is widest on sphere-hard"]["decided"] is True

    loose = by_target(check_targets(_with_se(_results(PAPER_LIKE), 0.10)))
    assert loose["sphere-hard: RHyME-OT > RHyME-TCC"]["decided"] is False
    assert "no: within 2 SE over seeds (+1.8)" in targets_table(list(loose.values()))

    # a failing part decides a conjunction on its own: medium XSkill far above RHyME-OT
    psr = {d: dict(m) for d, m in PAPER_LIKE.items()}
    psr["sphere-medium"]["xskill"] = 0.70
    broken = by_target(check_targets(_with_se(_results(psr), 0.05)))
    everywhere = broken["RHyME-OT > XSkill on every demonstrator"]
    assert everywhere["met"] is False and everywhere["decided"] is True

    trials = by_target(check_targets(_with_se(_results(PAPER_LIKE), 0.04, over="stderr")))
    assert trials["sphere-hard: RHyME-OT > RHyME-TCC"]["se_over"] == "trials"
    assert "yes, over trials (+4.4 SE)" in targets_table(list(trials.values()))
    none = by_target(check_targets(_results(PAPER_LIKE)))  # no standard errors at all
    assert none["sphere-hard: RHyME-OT > RHyME-TCC"]["decided"] is None
