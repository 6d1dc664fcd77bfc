"""Gym's algorithmic tasks (Copy, RepeatCopy, DuplicatedInput, Reverse, ReversedAddition,
ReversedAddition3), native: `qlearn.make("Copy-v0")`. See `tape.py` for the dynamics."""

from qlearn.envs.algorithmic.registration import REGISTERED_STEPS, constructor
from qlearn.envs.algorithmic.tape import AlgorithmicEnv, Task, flat_action, tuple_action
from qlearn.envs.algorithmic.tasks import TASKS

__all__ = ["REGISTERED_STEPS", "TASKS", "AlgorithmicEnv", "Task", "constructor", "flat_action", "tuple_action"]
