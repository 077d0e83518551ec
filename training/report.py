"""The reproduction report: a markdown table and a grouped bar chart (as the paper's Fig. 3)."""

from __future__ import annotations

from pathlib import Path

MODE_LABELS = {
    "xskill": "XSkill",
    "rhyme-tcc": "RHyME-TCC",
    "rhyme-ot": "RHyME-OT",
    "oracle": "OraclePairing",
}
ORDER = ("xskill", "rhyme-tcc", "rhyme-ot", "oracle")


def _modes(results: dict) -> list[str]:
    seen = {m for per_demo in results.values() for m in per_demo}
    return [m for m in ORDER if m in seen] + sorted(seen - set(ORDER))


def recall_stderr(entry: dict) -> float | None:
    """A cell's standard error of recall: over policy seeds where it has several, else over
    its trials (which understates how far a retrained policy moves)."""
    seed_se = entry.get("task_recall_seed_stderr")
    return seed_se if seed_se is not None else entry.get("diagnostics", {}).get("task_recall_stderr")


def markdown_table(results: dict, key: str | None = None) -> str:
    """Recall ± SE / imprecision (trials) per cell, or one diagnostic ``key`` as a percentage.
    A cell of several policy seeds shows their mean, the SE over seeds and the seed count."""
    modes = _modes(results)
    head = "| demonstrator | " + " | ".join(MODE_LABELS.get(m, m) for m in modes) + " |"
    rule = "|---|" + "---|" * len(modes)
    rows = [head, rule]
    for demo, per_mode in results.items():
        cells = []
        for m in modes:
            r = per_mode.get(m)
            if not r or (key and r.get("diagnostics", {}).get(key) is None):
                cells.append("-")
            elif key:
                cells.append(f"{r['diagnostics'][key]:.0%}")
            else:
                se = recall_stderr(r)
                recall = f"{r['task_recall']:.1%}" + (f" ± {se:.1%}" if se is not None else "")
                n_seeds = len(r.get("seeds", ()))
                count = f"{n_seeds} seeds, n={r['trials']}" if n_seeds > 1 else f"n={r['trials']}"
                cells.append(f"{recall} / {r['task_imprecision']:.0%} ({count})")
        rows.append(f"| {demo} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


# The paper's claims, as the reproduction checks them (issue #5; paper Fig. 3).
HARD = "sphere-hard"
OT_RECALL_ON_HARD = 0.53
ROBOT_PROMPT_RECALL = 0.80
DECIDED_AT_SE = 2.0  # a difference decides a claim when it is this many standard errors from 0


def check_targets(results: dict, robot_prompts: dict | None = None) -> list[dict]:
    """Each target as ``{"target", "measured", "met", "decided", "margins"}``.

    Orderings compare mean task recall per demonstrator: OraclePairing >= RHyME-OT,
    RHyME-OT > RHyME-TCC, RHyME-OT > XSkill everywhere with the widest margin on sphere-hard;
    then RHyME-OT's recall on sphere-hard and the robot-prompt recall of the sanity check.
    ``met`` is None when a result is missing.

    A claim is a conjunction of contrasts c_j (each > 0 when its part holds, e.g. recall(OT)
    - recall(TCC)), each with a standard error se_j from the cells' SEs over policy seeds
    (independent cells: se_j^2 = sum of their SE^2). The measurement ``decided`` the claim when
    every c_j > 2 se_j (it holds) or some c_j < -2 se_j (it fails); otherwise the difference
    is inside the seeds' spread and ``decided`` is False. ``decided`` is None when a cell has
    fewer than two seeds, since one policy's trials say nothing of the spread between
    retrainings. ``margins`` gives each c_j / se_j.
    """

    def cell(demo: str, mode: str, source: dict | None = None) -> dict | None:
        return (source if source is not None else results).get(demo, {}).get(mode)

    def recall(demo: str, mode: str, source: dict | None = None) -> float | None:
        entry = cell(demo, mode, source)
        return None if entry is None else float(entry["task_recall"])

    def contrast(
        plus: list, minus: list, offset: float = 0.0, source: dict | None = None
    ) -> tuple[float, float | None] | None:
        """sum(recall of plus) - sum(recall of minus) - offset, with its SE over seeds."""
        entries = [cell(*k, source) for k in plus + minus]
        if any(e is None for e in entries):
            return None
        value = sum(float(e["task_recall"]) for e in entries[: len(plus)]) - offset
        value -= sum(float(e["task_recall"]) for e in entries[len(plus) :])
        ses = [e.get("task_recall_seed_stderr") for e in entries]
        return value, None if None in ses else sum(se**2 for se in ses) ** 0.5

    def check(target: str, values: dict, test, contrasts: list, signed: bool = False) -> dict:
        known = all(v is not None for v in values.values()) and None not in contrasts
        met = bool(test(values)) if known else None
        decided, margins = None, None
        if known and all(se for _, se in contrasts):
            margins = [round(c / se, 2) for c, se in contrasts]
            decided = all(m > DECIDED_AT_SE for m in margins) or any(m < -DECIDED_AT_SE for m in margins)
        return {
            "target": target,
            "measured": values,
            "met": met,
            "decided": decided,
            "margins": margins,
            "signed": signed,
        }

    out = []
    for demo in results:
        out.append(
            check(
                f"{demo}: OraclePairing >= RHyME-OT",
                {m: recall(demo, m) for m in ("oracle", "rhyme-ot")},
                lambda v: v["oracle"] >= v["rhyme-ot"],
                [contrast([(demo, "oracle")], [(demo, "rhyme-ot")])],
            )
        )
        out.append(
            check(
                f"{demo}: RHyME-OT > RHyME-TCC",
                {m: recall(demo, m) for m in ("rhyme-ot", "rhyme-tcc")},
                lambda v: v["rhyme-ot"] > v["rhyme-tcc"],
                [contrast([(demo, "rhyme-ot")], [(demo, "rhyme-tcc")])],
            )
        )
    gaps = {
        d: (
            None
            if None in (recall(d, "rhyme-ot"), recall(d, "xskill"))
            else recall(d, "rhyme-ot") - recall(d, "xskill")
        )
        for d in results
    }
    out.append(
        check(
            "RHyME-OT > XSkill on every demonstrator",
            gaps,
            lambda v: min(v.values()) > 0,
            [contrast([(d, "rhyme-ot")], [(d, "xskill")]) for d in results],
            signed=True,
        )
    )
    if HARD in gaps:
        out.append(
            check(
                "the RHyME-OT - XSkill gap is widest on sphere-hard",
                gaps,
                lambda v: all(v[HARD] > g for d, g in v.items() if d != HARD),
                [
                    contrast([(HARD, "rhyme-ot"), (d, "xskill")], [(HARD, "xskill"), (d, "rhyme-ot")])
                    for d in results
                    if d != HARD
                ],
                signed=True,
            )
        )
        out.append(
            check(
                f"RHyME-OT task recall on sphere-hard >= {OT_RECALL_ON_HARD:.0%}",
                {"rhyme-ot": recall(HARD, "rhyme-ot")},
                lambda v: v["rhyme-ot"] >= OT_RECALL_ON_HARD,
                [contrast([(HARD, "rhyme-ot")], [], OT_RECALL_ON_HARD)],
            )
        )
    for demo, per_mode in (robot_prompts or {}).items():
        for mode in per_mode:
            rp = robot_prompts
            out.append(
                check(
                    f"{demo}/{mode} with robot prompts: task recall >= {ROBOT_PROMPT_RECALL:.0%}",
                    {mode: recall(demo, mode, rp)},
                    lambda v: next(iter(v.values())) >= ROBOT_PROMPT_RECALL,
                    [contrast([(demo, mode)], [], ROBOT_PROMPT_RECALL, rp)],
                )
            )
    return out


def targets_table(targets: list[dict]) -> str:
    rows = ["| target | measured | met | decided over seeds |", "|---|---|---|---|"]
    for t in targets:
        fmt = "{:+.0%}" if t.get("signed") else "{:.0%}"
        measured = ", ".join(f"{k} {'-' if v is None else fmt.format(v)}" for k, v in t["measured"].items())
        met = {True: "yes", False: "**no**", None: "not measured"}[t["met"]]
        margins = ", ".join(f"{m:+.1f}" for m in t.get("margins") or ())
        decided = {
            True: f"yes ({margins} SE)",
            False: f"no: within {DECIDED_AT_SE:.0f} SE ({margins})",
            None: "- (needs 2+ seeds per cell)" if t["met"] is not None else "-",
        }[t.get("decided")]
        rows.append(f"| {t['target']} | {measured} | {met} | {decided} |")
    return "\n".join(rows)


def plot_results(results: dict, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    modes, demos = _modes(results), list(results)
    width = 0.8 / max(1, len(modes))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), dpi=110)
    for ax, key, title in zip(
        axes, ("task_recall", "task_imprecision"), ("Task recall", "Task imprecision"), strict=True
    ):
        x = np.arange(len(demos))
        for i, m in enumerate(modes):
            cells = [results[d].get(m, {}) for d in demos]
            vals = [c.get(key, np.nan) for c in cells]
            # Recall carries its standard error (over seeds, else over trials) where recorded.
            err = [recall_stderr(c) or 0.0 for c in cells]
            ax.bar(
                x + (i - (len(modes) - 1) / 2) * width,
                vals,
                width,
                yerr=err if key == "task_recall" and any(err) else None,
                capsize=2,
                label=MODE_LABELS.get(m, m),
            )
        ax.set_xticks(x, demos)
        ax.set_ylim(0, 1)
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(frameon=False, fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_q5(document: dict, path: str | Path) -> None:
    """Q5: task recall (± standard error) of the RHyME-OT policy and the encoder's OT retrieval
    accuracy, against the share of paired clips the encoder was fine-tuned on."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    percent = [100 * s for s in document["shares"]]
    err = [e or 0.0 for e in document.get("task_recall_stderr", [])] or None
    fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=110)
    ax.errorbar(
        percent, document["task_recall"], yerr=err, marker="o", capsize=3, label="RHyME-OT task recall"
    )
    ax.plot(percent, document["encoder_ot"], marker="s", ls="--", label="encoder OT top-1 retrieval")
    ax.set_xlabel("paired clips used to fine-tune the encoder (%)")
    ax.set_ylim(0, 1)
    ax.set_title(f"Q5, {document['demonstrator']} ({document['trials']} trials per point)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_report(document: dict, markdown_path: str | Path, chart_path: str | Path) -> None:
    results = document["results"]
    plot_results(results, chart_path)
    lines = [
        f"# RHyME reproduction ({document['preset']} preset)",
        "",
        "Task recall (± its standard error: over policy seeds where a cell has several, else over"
        " trials) / task imprecision per demonstrator and training mode (trials = prompts x"
        " checkpoints, summed over seeds).",
        "",
        markdown_table(results),
        "",
    ]
    if document.get("robot_prompts"):
        robot = {d: r for d, r in document["robot_prompts"].items() if r}
        if robot:
            lines += [
                "Sanity check: the same policies prompted with held-out robot videos.",
                "",
                markdown_table(robot),
                "",
            ]
    if any("diagnostics" in r for per_mode in results.values() for r in per_mode.values()):
        lines += [
            "Prompt following: the share of rollouts that moved the prompt's first task.",
            "",
            markdown_table(results, "first_task_attempted"),
            "",
            "Prompt-specific recall: task recall minus the recall the same rollouts score against"
            " the other held-out compositions (what reading the prompt added; 0: the prompt was"
            " ignored, since held-out compositions share tasks).",
            "",
            markdown_table(results, "prompt_specific_recall"),
            "",
        ]
    lines += [
        "The paper's claims on this run (mean task recall over policy seeds; gaps are RHyME-OT minus"
        f" XSkill). A claim is decided when each of its differences lies more than {DECIDED_AT_SE:.0f}"
        " standard errors over seeds from zero (margins in SE).",
        "",
        targets_table(check_targets(results, document.get("robot_prompts"))),
        "",
        f"![results]({Path(chart_path).name})",
        "",
    ]
    if document.get("stage_seconds"):
        lines += [
            f"Time: {document['wall_time_s'] / 60:.1f} min in all over {document['invocations']} invocation(s), "
            f"{document['wall_time_s_after_data'] / 60:.1f} min after the data (RUN/timings.json).",
            "",
            "| stage | minutes |",
            "|---|---|",
            *(f"| {name} | {sec / 60:.1f} |" for name, sec in document["stage_seconds"].items()),
            "",
        ]
    Path(markdown_path).write_text("\n".join(lines))
