"""Gym's text render of an algorithmic task (`render_mode="ansi"`), as the book prints it:

    Total length of input instance: 4, step: 3
    ==========================================
    Observation Tape    :   DADC
    Output Tape         :   DA
    Targets             :   DADC

    Current reward      :   1.000
    Cumulative reward   :   2.000
    Action              :   Tuple(move over input: right,
                                  write to the output tape: True,
                                  prediction: A)

Cells -2 .. width+1 are drawn, blanks as spaces; the read head's cell is highlighted in green and
the symbol just written in green (right) or red (wrong), with ANSI colours as gym drew them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium.utils import colorize

from qlearn.envs.algorithmic.tape import Task

LABEL = "Observation Tape    : "
GRID_LABEL = "Observation Grid    : "


@dataclass(frozen=True)
class Frame:
    """What one render shows, as host values.

    Attributes:
        inputs: [width, rows] int, the input; head: (x, y) of the read head.
        target: the target symbols; write_head: how many are written.
        time: steps taken; last_action: (move, write, symbol) or None before the first step;
        last_reward, episode_return: floats.
    """

    inputs: np.ndarray
    head: tuple[int, int]
    target: list[int]
    write_head: int
    time: int
    last_action: tuple[int, int, int] | None
    last_reward: float
    episode_return: float


def _symbol(task: Task, value: int | None) -> str:
    return " " if value is None else task.symbols[value]


def _input_cell(frame: Frame, x: int, y: int) -> int | None:
    width, rows = frame.inputs.shape
    return int(frame.inputs[x, y]) if 0 <= x < width and 0 <= y < rows else None


def _observation_lines(task: Task, frame: Frame) -> str:
    """The input with the read head highlighted: one tape line, or a grid of rows -1 .. rows."""
    width = frame.inputs.shape[0]
    rows = [0] if task.rows == 1 else range(-1, task.rows + 1)
    lines = []
    for y in rows:
        cells = []
        for x in range(-2, width + 2):
            cell = _symbol(task, _input_cell(frame, x, y))
            cells.append(colorize(cell, "green", highlight=True) if (x, y) == tuple(frame.head) else cell)
        lines.append("".join(cells))
    label = LABEL if task.rows == 1 else GRID_LABEL
    return label + ("\n" + " " * len(label)).join(lines) + "\n"


def _target_cell(frame: Frame, i: int) -> int | None:
    return frame.target[i] if 0 <= i < len(frame.target) else None


def render_text(task: Task, frame: Frame) -> str:
    """The frame as gym's ansi render drew it."""
    header = f"Total length of input instance: {frame.inputs.shape[0]}, step: {frame.time}\n"
    output, targets = "Output Tape         : ", "Targets             : "
    written = frame.write_head
    for i in range(-2, len(frame.target) + 2):
        targets += _symbol(task, _target_cell(frame, i))
        if i < written - 1:
            output += _symbol(task, _target_cell(frame, i))
        elif i == written - 1:
            if frame.last_action is not None and frame.last_action[1] == 1:
                predicted = frame.last_action[2]
                colour = "green" if predicted == _target_cell(frame, i) else "red"
                output += colorize(task.symbols[predicted], colour, highlight=True)
            else:
                output += _symbol(task, _target_cell(frame, i))
    text = header + "=" * (len(header) - 1) + "\n" + _observation_lines(task, frame)
    text += output + "\n" + targets + "\n\n"
    if frame.last_action is None:
        return text + "\n" * 5
    move, write, symbol = frame.last_action
    return text + (f"Current reward      :   {frame.last_reward:.3f}\n"
                   f"Cumulative reward   :   {frame.episode_return:.3f}\n"
                   f"Action              :   Tuple(move over input: {task.moves[move]},\n"
                   f"                              write to the output tape: {write == 1},\n"
                   f"                              prediction: {task.symbols[symbol]})\n")
