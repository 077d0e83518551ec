"""The paper's claims, as a reproduction checks them (paper Fig. 3), on prompt following.

Task recall rewards a policy that ignores its prompt (``training.evaluation.prompting``), so
the orderings are judged on **prompt-specific recall** (``FIGURE``), and exact match is
compared where the paper's claim is about doing what the video shows:

* per demonstrator: OraclePairing >= RHyME-OT, RHyME-OT > RHyME-TCC;
* RHyME-OT > XSkill on every demonstrator, the gap widest on sphere-hard;
* RHyME-OT's exact match > XSkill's on every demonstrator;
* RHyME-OT's task recall on sphere-hard >= the paper's 53 % (the paper's own figure), and
  the robot-prompt sanity check (task recall >= 80 % with held-out robot videos).

A claim is a conjunction of contrasts c_j (each > 0 when its part holds, e.g. PSR(OT) -
PSR(TCC)), each with a standard error se_j = sqrt(sum of its cells' SE^2) (independent
cells). A cell's SE is over its policy seeds where it has two or more, else over its trials
(which understates how far a retrained policy moves: ``se_over`` says which). The claim is
``decided`` when every c_j > 2 se_j (it holds) or some c_j < -2 se_j (it fails); otherwise the
difference is inside the spread and ``decided`` is False. ``margins`` gives each c_j / se_j.
"""

from __future__ import annotations

from collections.abc import Callable

FIGURE = "prompt_specific_recall"
HARD = "sphere-hard"
OT_RECALL_ON_HARD = 0.53
ROBOT_PROMPT_RECALL = 0.80
DECIDED_AT_SE = 2.0  # a difference decides a claim when it is this many standard errors from 0

Cell = tuple[str, str]  # (demonstrator, mode)


def cell_stderr(entry: dict, figure: str) -> tuple[float | None, str]:
    """A cell's standard error of ``figure`` and what it is over ("seeds" or "trials")."""
    seed_se = entry.get(f"{figure}_seed_stderr")
    if seed_se is not None:
        return float(seed_se), "seeds"
    trial_se = entry.get(f"{figure}_stderr", entry.get("diagnostics", {}).get(f"{figure}_stderr"))
    return (None if trial_se is None else float(trial_se)), "trials"


class _Judge:
    """Reads cells of one results table and turns contrasts into target rows."""

    def __init__(self, results: dict) -> None:
        self.results = results

    def value(self, cell: Cell, figure: str) -> float | None:
        entry = self.results.get(cell[0], {}).get(cell[1])
        value = None if entry is None else entry.get(figure)
        return None if value is None else float(value)

    def contrast(
        self, plus: list[Cell], minus: list[Cell], figure: str, offset: float = 0.0
    ) -> tuple[float, float | None, str] | None:
        """sum(figure of plus) - sum(figure of minus) - offset, its SE and what the SE is over."""
        cells = plus + minus
        values = [self.value(c, figure) for c in cells]
        if any(v is None for v in values):
            return None
        value = sum(values[: len(plus)]) - sum(values[len(plus) :]) - offset  # type: ignore[arg-type]
        errors = [cell_stderr(self.results[d][m], figure) for d, m in cells]
        ses = [se for se, _ in errors]
        over = "seeds" if all(o == "seeds" for _, o in errors) else "trials"
        return value, None if None in ses else sum(se**2 for se in ses) ** 0.5, over  # type: ignore[operator]

    def target(
        self,
        target: str,
        figure: str,
        measured: dict,
        test: Callable[[dict], bool],
        contrasts: list,
        signed: bool = False,
    ) -> dict:
        known = all(v is not None for v in measured.values()) and None not in contrasts
        met = bool(test(measured)) if known else None
        decided, margins, over = None, None, None
        if known and all(se for _, se, _ in contrasts):
            margins = [round(c / se, 2) for c, se, _ in contrasts]
            decided = all(m > DECIDED_AT_SE for m in margins) or any(m < -DECIDED_AT_SE for m in margins)
            over = "seeds" if all(o == "seeds" for _, _, o in contrasts) else "trials"
        return {
            "target": target,
            "figure": figure,
            "measured": measured,
            "met": met,
            "decided": decided,
            "se_over": over,
            "margins": margins,
            "signed": signed,
        }


def check_targets(results: dict, robot_prompts: dict | None = None) -> list[dict]:
    """Each claim (module docstring) as ``{"target", "figure", "measured", "met", "decided",
    "se_over", "margins", "signed"}``; ``met`` is None when a cell is missing."""
    judge = _Judge(results)
    psr = FIGURE
    out = []
    for demo in results:
        ot, tcc, oracle = (demo, "rhyme-ot"), (demo, "rhyme-tcc"), (demo, "oracle")
        out.append(
            judge.target(
                f"{demo}: OraclePairing >= RHyME-OT",
                psr,
                {"oracle": judge.value(oracle, psr), "rhyme-ot": judge.value(ot, psr)},
                lambda v: v["oracle"] >= v["rhyme-ot"],
                [judge.contrast([oracle], [ot], psr)],
            )
        )
        out.append(
            judge.target(
                f"{demo}: RHyME-OT > RHyME-TCC",
                psr,
                {"rhyme-ot": judge.value(ot, psr), "rhyme-tcc": judge.value(tcc, psr)},
                lambda v: v["rhyme-ot"] > v["rhyme-tcc"],
                [judge.contrast([ot], [tcc], psr)],
            )
        )
    for figure, what in ((psr, ""), ("exact_match", " in exact match")):
        gaps = {d: _gap(judge, d, figure) for d in results}
        out.append(
            judge.target(
                f"RHyME-OT > XSkill{what} on every demonstrator",
                figure,
                gaps,
                lambda v: min(v.values()) > 0,
                [judge.contrast([(d, "rhyme-ot")], [(d, "xskill")], figure) for d in results],
                signed=True,
            )
        )
        if HARD in gaps and figure == psr:
            # Against no other demonstrator the claim is not measured (not vacuously met).
            widest = [
                judge.contrast(
                    [(HARD, "rhyme-ot"), (d, "xskill")], [(HARD, "xskill"), (d, "rhyme-ot")], figure
                )
                for d in results
                if d != HARD
            ] or [None]
            out.append(
                judge.target(
                    "the RHyME-OT - XSkill gap is widest on sphere-hard",
                    figure,
                    gaps,
                    lambda v: all(v[HARD] > g for d, g in v.items() if d != HARD),
                    widest,
                    signed=True,
                )
            )
    if HARD in results:
        out.append(
            judge.target(
                f"RHyME-OT task recall on sphere-hard >= {OT_RECALL_ON_HARD:.0%}",
                "task_recall",
                {"rhyme-ot": judge.value((HARD, "rhyme-ot"), "task_recall")},
                lambda v: v["rhyme-ot"] >= OT_RECALL_ON_HARD,
                [judge.contrast([(HARD, "rhyme-ot")], [], "task_recall", OT_RECALL_ON_HARD)],
            )
        )
    robot = _Judge(robot_prompts or {})
    for demo, per_mode in (robot_prompts or {}).items():
        for mode in per_mode:
            out.append(
                robot.target(
                    f"{demo}/{mode} with robot prompts: task recall >= {ROBOT_PROMPT_RECALL:.0%}",
                    "task_recall",
                    {mode: robot.value((demo, mode), "task_recall")},
                    lambda v: next(iter(v.values())) >= ROBOT_PROMPT_RECALL,
                    [robot.contrast([(demo, mode)], [], "task_recall", ROBOT_PROMPT_RECALL)],
                )
            )
    return out


def _gap(judge: _Judge, demo: str, figure: str) -> float | None:
    ot, xskill = judge.value((demo, "rhyme-ot"), figure), judge.value((demo, "xskill"), figure)
    return None if ot is None or xskill is None else ot - xskill


def targets_table(targets: list[dict]) -> str:
    rows = ["| target | on | measured | met | decided |", "|---|---|---|---|---|"]
    for t in targets:
        fmt = "{:+.1%}" if t.get("signed") else "{:.1%}"
        measured = ", ".join(f"{k} {'-' if v is None else fmt.format(v)}" for k, v in t["measured"].items())
        met = {True: "yes", False: "**no**", None: "not measured"}[t["met"]]
        margins = ", ".join(f"{m:+.1f}" for m in t.get("margins") or ())
        over = t.get("se_over") or "seeds"
        decided = {
            True: f"yes, over {over} ({margins} SE)",
            False: f"no: within {DECIDED_AT_SE:.0f} SE over {over} ({margins})",
            None: "-",
        }[t.get("decided")]
        figure = t.get("figure", "task_recall").replace("_", " ")
        rows.append(f"| {t['target']} | {figure} | {measured} | {met} | {decided} |")
    return "\n".join(rows)
