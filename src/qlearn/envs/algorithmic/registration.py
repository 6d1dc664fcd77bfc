"""How `make` builds the algorithmic tasks: gym 0.19's registrations (200 steps each)."""

from __future__ import annotations

from qlearn.envs._checks import check_max_steps
from qlearn.envs.algorithmic.tape import AlgorithmicEnv
from qlearn.envs.algorithmic.tasks import TASKS

# gym 0.19's registrations: max_episode_steps 200 each (no episode gets that far).
REGISTERED_STEPS = 200


def constructor(task_id: str):
    """`make`'s constructor of the task `task_id`: its one option is the time limit."""
    def build(max_episode_steps: int | None = REGISTERED_STEPS) -> AlgorithmicEnv:
        return AlgorithmicEnv(TASKS[task_id], max_episode_steps=check_max_steps(max_episode_steps))

    build.__name__ = build.__qualname__ = task_id.split("-")[0]
    return build
