"""Tasks: each provides Jacobian rows and a commanded task acceleration (OSC) or force (IWIS)."""

from service.tasks.base import Task, TaskTerms

__all__ = ["Task", "TaskTerms"]
