"""What the board knows of a task from the task catalogue: deprecated or not, fixed-camera or
not, its place in the order of tables; and the plans whose tables go with deprecated tasks."""

from __future__ import annotations

from oostraj_bench.board.rows import Board
from oostraj_bench.evaluation.catalogue import default_registry


def deprecation(task: str) -> str:
    """Why ``task`` is deprecated ("" for a current or unregistered task), from the registry."""
    reg = default_registry()
    return reg.get(task).deprecated if reg.has(task) else ""


#: What the board says of a fixed-camera task (:attr:`~oostraj_bench.data.tasks.TaskSpec.fixed_camera`).
FIXED_CAMERA_NOTE = ("Fixed camera: every scene, train and test alike, is seen by the same pole (the paper's regime, "
                     "as Vi-Fi's one camera); exempt from the distinct-camera rule, which this task exists to break. "
                     "A model may memorise the camera here; compare it with the other tasks to see how much it did.")


def summary(task: str) -> str:
    """The catalogue's one-line summary of ``task`` ("" for an unregistered task)."""
    reg = default_registry()
    return reg.get(task).summary if reg.has(task) else ""


def fixed_camera(task: str) -> bool:
    """Whether ``task`` is registered as a fixed-camera task."""
    reg = default_registry()
    return reg.has(task) and reg.get(task).fixed_camera


def ordered(boards: list[Board]) -> list[Board]:
    """Current tasks' tables first, deprecated ones after; within each, registered tasks in the
    registry's order (the static task first, the highway last), then any other task by name."""
    ids = default_registry().registration_order()
    pos = {t: i for i, t in enumerate(ids)}
    return sorted(boards, key=lambda b: (bool(deprecation(b.task)), pos.get(b.task, len(ids)), b.task, b.task_hash))


def as_plans(plan) -> list:
    """``plan`` (None, one :class:`~oostraj_bench.evaluation.plan.Plan` or several) as a list."""
    if plan is None:
        return []
    return list(plan) if isinstance(plan, (list, tuple)) else [plan]


def plan_is_deprecated(plan) -> bool:
    """Whether every task of ``plan`` is deprecated (its tables are folded with those tasks)."""
    return bool(plan.tasks) and all(deprecation(t) for t in plan.tasks)


def plan_heading(plan) -> str:
    """The heading of a plan's tables: the paper's tables on the plan's tasks."""
    return "The paper's tables on " + ", ".join(plan.tasks)
