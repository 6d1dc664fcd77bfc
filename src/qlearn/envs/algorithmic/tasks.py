"""The six algorithmic tasks of gym 0.19 (`gym/envs/algorithmic/`): their targets and numbers.

| id | base | moves | target | window, promotion |
|---|---|---|---|---|
| Copy-v0 | 5 | tape | the input | 10, -1.0 |
| RepeatCopy-v0 | 5 | tape | input, reversed input, input | 50, -0.1 |
| DuplicatedInput-v0 | 5 | tape | every second symbol of an input of doubled symbols | 10, -1.0 |
| Reverse-v0 | 2 | tape | the reversed input (the curriculum starts at 1) | 50, -0.1 |
| ReversedAddition-v0 | 3 | grid | column sums with carry, least significant first, 2 rows | 10, -1.0 |
| ReversedAddition3-v0 | 3 | grid | the same with 3 rows | 10, -1.0 |
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from qlearn.envs.algorithmic.tape import GRID_MOVES, MAX_WIDTH, TAPE_MOVES, Task

COLUMNS = jnp.arange(MAX_WIDTH)


def _plain_input(draw, size):
    """The drawn symbols, `size` of them (every task but DuplicatedInput)."""
    return draw, size.astype(jnp.int32)


def _duplicated_input(draw, size):
    """Gym's DuplicatedInput: `max(size, 2) // 2` symbols, each written twice."""
    pairs = jnp.maximum(size, 2) // 2
    return draw[COLUMNS // 2], (2 * pairs).astype(jnp.int32)


def _copy_target(inputs, width):
    return inputs[:, 0], width


def _reverse_target(inputs, width):
    return inputs[jnp.clip(width - 1 - COLUMNS, 0, MAX_WIDTH - 1), 0], width


def _repeat_copy_target(inputs, width):
    """input, reversed input, input: `3 * width` symbols."""
    index = jnp.arange(3 * MAX_WIDTH)
    part, column = index // jnp.maximum(width, 1), index % jnp.maximum(width, 1)
    source = jnp.where(part == 1, width - 1 - column, column)
    return inputs[jnp.clip(source, 0, MAX_WIDTH - 1), 0], 3 * width


def _duplicated_target(inputs, width):
    """Every second input symbol: `width // 2` of them."""
    return inputs[jnp.clip(2 * COLUMNS[: MAX_WIDTH // 2], 0, MAX_WIDTH - 1), 0], width // 2


def _addition_target(base: int):
    def target(inputs, width):
        """The column sums in `base`, least significant first, then the last carry if any."""
        def column(carry, xs):
            digits, inside = xs
            total = digits.sum() + carry
            return jnp.where(inside, total // base, carry), total % base

        carry, sums = jax.lax.scan(column, jnp.int32(0), (inputs, COLUMNS < width))
        padded = jnp.concatenate([sums, jnp.zeros(1, jnp.int32)])
        extended = jnp.where(jnp.arange(MAX_WIDTH + 1) == width, carry, padded)
        return extended.astype(jnp.int32), width + (carry > 0).astype(jnp.int32)

    return target


def _tape_limit(width, target_length):
    return width + target_length + 4


def _addition_limit(width, target_length):
    """Gym's quirk, kept: twice the input's width, whatever the carry adds to the target."""
    del target_length
    return 2 * width + 4


LETTERS = "ABCDE"


def _tape_task(id, base, target, max_target, *, input_from_draw=_plain_input, window=10, promotion=-1.0,
               start=2, threshold=25.0) -> Task:
    return Task(id=id, base=base, moves=TAPE_MOVES, rows=1, max_target=max_target, target=target,
                input_from_draw=input_from_draw, time_limit=_tape_limit, window=window,
                promotion_shortfall=promotion, starting_min_length=start, reward_threshold=threshold,
                symbols=LETTERS[:base])


def _addition_task(id, rows) -> Task:
    return Task(id=id, base=3, moves=GRID_MOVES, rows=rows, max_target=MAX_WIDTH + 1, target=_addition_target(3),
                input_from_draw=_plain_input, time_limit=_addition_limit, window=10, promotion_shortfall=-1.0,
                starting_min_length=2, reward_threshold=25.0, symbols="012")


TASKS = {
    "Copy-v0": _tape_task("Copy-v0", 5, _copy_target, MAX_WIDTH),
    "RepeatCopy-v0": _tape_task("RepeatCopy-v0", 5, _repeat_copy_target, 3 * MAX_WIDTH, window=50,
                                promotion=-0.1, threshold=75.0),
    "DuplicatedInput-v0": _tape_task("DuplicatedInput-v0", 5, _duplicated_target, MAX_WIDTH // 2,
                                     input_from_draw=_duplicated_input, threshold=9.0),
    "Reverse-v0": _tape_task("Reverse-v0", 2, _reverse_target, MAX_WIDTH, window=50, promotion=-0.1, start=1),
    "ReversedAddition-v0": _addition_task("ReversedAddition-v0", 2),
    "ReversedAddition3-v0": _addition_task("ReversedAddition3-v0", 3),
}
