"""Divergence is found per lane, told in one sentence, and non-finite options are refused up front
(issue 14, item 3)."""

from __future__ import annotations

import dataclasses
import math
import pickle

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from qlearn.agents.dqn import DQNConfig
from qlearn.divergence import (
    DivergedLane, check_finite_options, divergence_sentence, find_diverged_lanes, learning_rate_hint,
    non_finite_lanes, raise_if_diverged,
)
from qlearn.errors import QlearnError, TrainingDiverged
from qlearn.schedules import Schedule
from qlearn.training import TrainConfig


def test_non_finite_lanes_flags_exactly_the_lanes_with_a_nan_or_an_inf_in_any_float_leaf():
    state = {"w": jnp.zeros((4, 3, 2)).at[2, 1, 0].set(jnp.nan), "loss": jnp.array([0.0, jnp.inf, 0.0, 0.0]),
             "step": jnp.array([5, 5, 5, 5], jnp.int32), "done": jnp.zeros(4, bool)}
    assert non_finite_lanes(state).tolist() == [False, True, True, False]
    assert jax.jit(non_finite_lanes)(state).tolist() == [False, True, True, False]  # usable inside the program
    on_host = non_finite_lanes(jax.tree.map(np.asarray, state), xp=np)  # numpy: no XLA program
    assert isinstance(on_host, np.ndarray) and on_host.tolist() == [False, True, True, False]
    assert non_finite_lanes({"step": state["step"]}) is None  # nothing that can be non-finite


def test_a_learning_rate_of_inf_diverges_its_lane_and_only_it():
    """The issue's `--learning-rate inf`, as a grid of two learning rates over a linear Q-network."""
    learning_rates = jnp.array([1e-3, jnp.inf])

    def learn(learning_rate, params):
        def loss(params):
            q = jnp.array([1.0, 2.0, 3.0]) @ params  # Q-values of one state
            return jnp.mean((q - jnp.array([1.0, 0.0])) ** 2)

        optimizer = optax.sgd(learning_rate)
        opt_state = optimizer.init(params)
        for _ in range(3):
            value, grads = jax.value_and_grad(loss)(params)
            updates, opt_state = optimizer.update(grads, opt_state)
            params = optax.apply_updates(params, updates)
        return params, value, jnp.array([1.0, 2.0, 3.0]) @ params

    params, losses, q_values = jax.vmap(learn)(learning_rates, jnp.full((2, 3, 2), 0.1))
    lanes = find_diverged_lanes({"loss": losses, "parameters": params, "Q-values": q_values},
                                steps=np.array([300, 300]), seeds=2)
    assert lanes == [DivergedLane(lane=1, point=0, seed=1, step=300, parts=("loss", "parameters", "Q-values"))]


def test_the_sentence_names_the_seed_the_step_what_and_the_hint():
    lanes = [DivergedLane(lane=2, point=0, seed=2, step=12_345, parts=("Q-values",))]
    assert divergence_sentence(lanes, 1, learning_rate_hint("learning rate", 1e3)) == (
        "Seed 2 diverged by step 12,345: its Q-values are not finite, so training stopped and the last "
        "checkpoint with finite numbers is kept; try a smaller learning rate (now 1e+03).")


def test_the_sentence_says_when_nothing_was_saved():
    lanes = [DivergedLane(lane=0, point=0, seed=0, step=16_384, parts=("loss", "parameters"))]
    assert divergence_sentence(lanes, 1, "try a smaller learning rate (now 1e+30)", checkpoint_kept=False) == (
        "Seed 0 diverged by step 16,384: its loss and parameters are not finite, so training stopped and nothing "
        "was saved (it diverged within its first chunk); try a smaller learning rate (now 1e+30).")


def test_a_grid_names_the_point_and_counts_the_other_lanes_earliest_first():
    q = jnp.zeros((6, 2)).at[3].set(jnp.nan).at[5].set(jnp.inf)
    loss = jnp.zeros(6).at[3].set(jnp.nan)
    with pytest.raises(TrainingDiverged) as raised:
        raise_if_diverged({"loss": loss, "Q-values": q, "unused": None}, steps=[9, 9, 9, 700, 9, 650],
                          seeds=2, n_points=3, hint=learning_rate_hint("alpha", 0.5))
    error = raised.value
    assert [lane.lane for lane in error.lanes] == [5, 3]  # lane 5 was found at the earlier step
    assert str(error).startswith("Seed 1 of grid point 2 diverged by step 650 (and 1 more lane): its Q-values are "
                                 "not finite")
    assert str(error).endswith("try a smaller alpha (now 0.5).")
    assert error.lanes[1].parts == ("loss", "Q-values") and isinstance(error, QlearnError)
    assert pickle.loads(pickle.dumps(error)).lanes == error.lanes  # crosses process boundaries (Ray) whole


def test_finite_lanes_raise_nothing():
    raise_if_diverged({"Q-values": jnp.ones((3, 4))}, steps=[1, 2, 3], seeds=3, n_points=1, hint="unused")


def float_fields(cls):
    return [f for f in dataclasses.fields(cls) if isinstance(f.default, float)]


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
@pytest.mark.parametrize("field", [f.name for f in float_fields(DQNConfig)])
def test_every_float_option_of_a_dqn_refuses_nan_and_inf(field, bad):
    config = TrainConfig(algo="dqn", dqn=dataclasses.replace(DQNConfig(), **{field: bad}))
    option = "--" + field.replace("_", "-")
    with pytest.raises(QlearnError, match=f"^{option} \\(dqn.{field}\\) is {bad}, but numeric options must be finite"):
        check_finite_options(config)


@pytest.mark.parametrize("field", [f.name for f in float_fields(TrainConfig)] + ["target_return"])
def test_every_float_option_of_training_refuses_nan_and_inf_alone_in_a_grid_or_a_schedule(field):
    for bad in (math.nan, [0.1, math.inf], Schedule(jnp.float32(0.5), jnp.float32(-jnp.inf), jnp.float32(10.0))):
        with pytest.raises(QlearnError, match=f"^--{field.replace('_', '-')}"):
            check_finite_options(TrainConfig(**{field: bad}))


def test_env_options_and_sane_configs():
    with pytest.raises(QlearnError, match=r"^--env-arg reward_scale \(env_kwargs\['reward_scale'\]\) is nan"):
        check_finite_options(TrainConfig(env_kwargs={"reward_scale": math.nan}))
    for config in (TrainConfig(), TrainConfig(algo="dqn", dqn=DQNConfig(max_grad_norm=None)),
                   TrainConfig(alpha=[0.1, 0.5], epsilon=Schedule(0.5, 0.0, 100.0), env_kwargs={"map": ["SF", "HG"]})):
        check_finite_options(config)
