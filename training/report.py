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


def markdown_table(results: dict) -> str:
    modes = _modes(results)
    head = "| demonstrator | " + " | ".join(MODE_LABELS.get(m, m) for m in modes) + " |"
    rule = "|---|" + "---|" * len(modes)
    rows = [head, rule]
    for demo, per_mode in results.items():
        cells = []
        for m in modes:
            r = per_mode.get(m)
            cells.append(
                f"{r['task_recall']:.0%} / {r['task_imprecision']:.0%} (n={r['trials']})" if r else "-"
            )
        rows.append(f"| {demo} | " + " | ".join(cells) + " |")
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
            vals = [results[d].get(m, {}).get(key, np.nan) for d in demos]
            ax.bar(x + (i - (len(modes) - 1) / 2) * width, vals, width, label=MODE_LABELS.get(m, m))
        ax.set_xticks(x, demos)
        ax.set_ylim(0, 1)
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(frameon=False, fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_report(document: dict, markdown_path: str | Path, chart_path: str | Path) -> None:
    results = document["results"]
    plot_results(results, chart_path)
    lines = [
        f"# RHyME reproduction ({document['preset']} preset)",
        "",
        "Task recall / task imprecision per demonstrator and training mode (trials = prompts x checkpoints).",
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
    lines += [f"![results]({Path(chart_path).name})", ""]
    Path(markdown_path).write_text("\n".join(lines))
