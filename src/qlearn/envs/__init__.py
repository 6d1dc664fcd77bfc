"""Functional JAX environments that match Gymnasium step for step, and the Gymnasium bridge."""

from qlearn.envs.acrobot import Acrobot
from qlearn.envs.cartpole import CartPole
from qlearn.envs.cliff_walking import CliffWalking
from qlearn.envs.core import EnvSpec, NativeEnv, TabularEnv, TransitionTable
from qlearn.envs.frozen_lake import FrozenLake, generate_random_map
from qlearn.envs.gymnasium import HostEnv
from qlearn.envs.mountain_car import MountainCar
from qlearn.envs.pendulum import Pendulum
from qlearn.envs.registry import make, native_ids, register, to_gymnasium
from qlearn.envs.taxi import Taxi
from qlearn.envs import wrappers  # noqa: E402 (after the envs it wraps)
from qlearn.envs.wrappers import discrete_actions, discretize, normalize_observation, observation_stats
from qlearn.envs.history import observation_history
from qlearn.envs.tabular_table import tabular_env

__all__ = [
    "Acrobot",
    "CartPole",
    "CliffWalking",
    "EnvSpec",
    "FrozenLake",
    "HostEnv",
    "MountainCar",
    "NativeEnv",
    "Pendulum",
    "TabularEnv",
    "Taxi",
    "TransitionTable",
    "discrete_actions",
    "discretize",
    "generate_random_map",
    "make",
    "native_ids",
    "normalize_observation",
    "observation_history",
    "observation_stats",
    "register",
    "tabular_env",
    "to_gymnasium",
    "wrappers",
]
