"""Task Recall / Task Imprecision of policies prompted with demonstrator videos."""

from training.evaluation.metrics import task_imprecision, task_recall

__all__ = ["task_imprecision", "task_recall"]
