"""The reproduction report: markdown tables and a bar chart (as the paper's Fig. 3), led by
prompt following (prompt-specific recall, exact match), the paper's metrics beside them."""

from __future__ import annotations

from pathlib import Path

from training.claims import DECIDED_AT_SE, cell_stderr, check_targets, targets_table

MODE_LABELS = {
    "xskill": "XSkill",
    "xskill+whiten": "XSkill+whiten",
    "rhyme-tcc": "RHyME-TCC",
    "rhyme-ot": "RHyME-OT",
    "oracle": "OraclePairing",
}
ORDER = ("xskill", "xskill+whiten", "rhyme-tcc", "rhyme-ot", "oracle")
# The figures of a results cell, in the order the report leads with them.
FIGURES = {
    "prompt_specific_recall": "Prompt-specific recall",
    "exact_match": "Exact match",
    "task_recall": "Task recall",
}


def _modes(results: dict) -> list[str]:
    seen = {m for per_demo in results.values() for m in per_demo}
    return [m for m in ORDER if m in seen] + sorted(seen - set(ORDER))


def figure_cell(entry: dict | None, figure: str) -> str:
    """ "x% ± se%" for one cell (the SE over seeds where it has several, else over trials)."""
    value = None if entry is None else entry.get(figure)
    if value is None:
        return "-"
    se, _ = cell_stderr(entry, figure)  # type: ignore[arg-type]
    return f"{value:.1%}" + (f" ± {se:.1%}" if se is not None else "")


def _table(results: dict, cell_text) -> str:
    """A markdown table of demonstrators x modes, each cell ``cell_text(entry or None)``."""
    modes = _modes(results)
    rows = [
        "| demonstrator | " + " | ".join(MODE_LABELS.get(m, m) for m in modes) + " |",
        "|---|" + "---|" * len(modes),
    ]
    for demo, per_mode in results.items():
        rows.append(f"| {demo} | " + " | ".join(cell_text(per_mode.get(m)) for m in modes) + " |")
    return "\n".join(rows)


def markdown_table(results: dict, figure: str = "prompt_specific_recall") -> str:
    """One figure per cell (``FIGURES``; ± its SE), with trials and seeds in the recall table."""

    def text(r: dict | None) -> str:
        cell = figure_cell(r, figure)
        if r and figure == "task_recall":
            n_seeds = len(r.get("seeds", ()))
            count = f"{n_seeds} seeds, n={r['trials']}" if n_seeds > 1 else f"n={r['trials']}"
            cell += f" / {r['task_imprecision']:.0%} ({count})"
        return cell

    return _table(results, text)


def null_prompt_table(results: dict) -> str:
    """Each cell's null-prompt control: task recall (vs the held-out compositions) / tasks per trial."""

    def text(r: dict | None) -> str:
        null = (r or {}).get("null_prompt")
        return "-" if not null else f"{null['task_recall']:.1%} / {null['tasks_per_trial']:.2f}"

    return _table(results, text)


def steering_table(steering: dict) -> str:
    """One row per demonstrator and mode, one column per task: ``task_steering``'s differences."""
    from sim.compositions import CANONICAL_ORDER

    rows = [
        "| demonstrator | mode | " + " | ".join(CANONICAL_ORDER) + " |",
        "|---|---|" + "---|" * len(CANONICAL_ORDER),
    ]
    for demo, per_mode in steering.items():
        for mode, tasks in per_mode.items():
            cells = [
                "-" if tasks[t]["steering"] is None else f"{tasks[t]['steering']:+.2f}"
                for t in CANONICAL_ORDER
            ]
            rows.append(f"| {demo} | {MODE_LABELS.get(mode, mode)} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def plot_results(
    results: dict, path: str | Path, blind: dict | None = None, perfect: dict | None = None
) -> None:
    """Prompt-specific recall, exact match and task recall per demonstrator and mode (± SE),
    with the prompt set's blind ceiling drawn on the exact-match and recall panels and the
    prompt-specific recall of doing exactly each prompt (``perfect``) on the first."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    modes, demos = _modes(results), list(results)
    width = 0.8 / max(1, len(modes))
    fig, axes = plt.subplots(1, len(FIGURES), figsize=(14, 3.8), dpi=110)
    for ax, (key, title) in zip(axes, FIGURES.items(), strict=True):
        x = np.arange(len(demos))
        for i, m in enumerate(modes):
            cells = [results[d].get(m) or {} for d in demos]
            vals = [np.nan if c.get(key) is None else c[key] for c in cells]
            err = [cell_stderr(c, key)[0] or 0.0 for c in cells]
            ax.bar(
                x + (i - (len(modes) - 1) / 2) * width,
                vals,
                width,
                yerr=err if any(err) else None,
                capsize=2,
                label=MODE_LABELS.get(m, m),
            )
        if blind and key in blind:
            ax.axhline(blind[key], color="k", ls="--", lw=1, label="blind ceiling")
        if key == "prompt_specific_recall" and (perfect or {}).get(key) is not None:
            ax.axhline(perfect[key], color="k", ls=":", lw=1, label="doing exactly each prompt")
        ax.set_xticks(x, demos)
        ax.set_ylim(
            min(0.0, np.nanmin([c.get(key) or 0 for d in demos for c in results[d].values()]) - 0.05), 1
        )
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(frameon=False, fontsize=7)
    axes[1].legend(
        frameon=False,
        fontsize=7,
        handles=[h for h in axes[1].get_lines() if h.get_label() == "blind ceiling"],
    )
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
    blind = document.get("blind_ceiling")
    plot_results(results, chart_path, blind, document.get("perfect_following"))
    lines = [f"# RHyME reproduction ({document['preset']} preset)", ""]
    if document.get("holdout"):
        per = document.get("prompts_per_composition") or {}
        lines += [
            f"Held-out compositions ({len(document['holdout'])}; prompts per composition per demonstrator:"
            f" {', '.join(str(v) for v in per.values()) or '-'}):",
            "",
            *(f"- {', '.join(c)}" for c in document["holdout"]),
            "",
        ]
    if blind:
        lines += [
            f"Blind ceiling of these prompts (the best one fixed composition, executed perfectly,"
            f" scores without reading them): task recall {blind['task_recall']:.1%}"
            f" ({', '.join(blind['task_recall_by'])}), exact match {blind['exact_match']:.1%}.",
            "",
        ]
    perfect = document.get("perfect_following")
    if perfect and perfect.get("prompt_specific_recall") is not None:
        lines += [
            "A policy doing exactly each prompt would score prompt-specific recall"
            f" {perfect['prompt_specific_recall']:.1%} (task recall and exact match 100%): the scale"
            " of the first table below.",
            "",
        ]
    lines += [
        "Prompt-specific recall: task recall minus the recall the same rollouts score against the"
        " other held-out compositions (what reading the prompt bought; 0: the prompt was ignored)."
        " ± its standard error over policy seeds where a cell has several, else over trials.",
        "",
        markdown_table(results, "prompt_specific_recall"),
        "",
        "Exact match: the share of trials that completed every prompted task and no other.",
        "",
        markdown_table(results, "exact_match"),
        "",
        "Task recall (the paper's metric) / task imprecision (trials = prompts x checkpoints,"
        " summed over seeds).",
        "",
        markdown_table(results, "task_recall"),
        "",
    ]
    if document.get("task_steering"):
        lines += [
            "Task steering: per task, the share of trials that completed it when the prompt showed it"
            " minus the share when it did not (1: done exactly when shown; 0: the video does not move it).",
            "",
            steering_table(document["task_steering"]),
            "",
        ]
    if any((r or {}).get("null_prompt") for per_mode in results.values() for r in per_mode.values()):
        lines += [
            "Null-prompt control (the same checkpoints prompted with a still of the start state in the"
            " demonstrator's embodiment): task recall against the held-out compositions / tasks completed"
            " per trial.",
            "",
            null_prompt_table(results),
            "",
        ]
    robot = {d: r for d, r in (document.get("robot_prompts") or {}).items() if r}
    if robot:
        lines += [
            "Sanity check: the same policies prompted with held-out robot videos (task recall).",
            "",
            markdown_table(robot, "task_recall"),
            "",
        ]
    lines += [
        "The paper's claims on this run, judged on prompt-specific recall (gaps are RHyME-OT minus"
        f" XSkill). A claim is decided when each of its differences lies more than {DECIDED_AT_SE:.0f}"
        " standard errors from zero (margins in SE; over seeds where every cell has several, else"
        " over trials).",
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
