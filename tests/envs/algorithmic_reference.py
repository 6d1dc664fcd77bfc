"""Gym 0.19's algorithmic tasks in plain Python, written from the spec for the parity tests.

It follows gym's `AlgorithmicEnv` line for line (a Python list of shortfalls, `time > time_limit`,
write then move) and draws from given uniforms the way the native env's reset reads them: the
size offset `floor(3 u[0])`, then one symbol `floor(base u)` per input cell, column-major.
"""

from __future__ import annotations

import math

SPECS = {
    # id: (base, moves, rows, window, promotion shortfall, starting min_length, symbols)
    "Copy-v0": (5, ["left", "right"], 1, 10, -1.0, 2, "ABCDE"),
    "RepeatCopy-v0": (5, ["left", "right"], 1, 50, -0.1, 2, "ABCDE"),
    "DuplicatedInput-v0": (5, ["left", "right"], 1, 10, -1.0, 2, "ABCDE"),
    "Reverse-v0": (2, ["left", "right"], 1, 50, -0.1, 1, "AB"),
    "ReversedAddition-v0": (3, ["left", "right", "up", "down"], 2, 10, -1.0, 2, "012"),
    "ReversedAddition3-v0": (3, ["left", "right", "up", "down"], 3, 10, -1.0, 2, "012"),
}
MAX_WIDTH = 32


class Reference:
    def __init__(self, task_id: str):
        self.id = task_id
        self.base, self.moves, self.rows, self.last, self.promotion, self.min_length, self.symbols = SPECS[task_id]
        self.reward_shortfalls: list[float] = []
        self.episode_total_reward = None

    # -- the task's own pieces
    def input_from(self, draw: list[list[int]], size: int) -> list[list[int]]:
        if self.id == "DuplicatedInput-v0":
            size = max(size, 2)
            return [draw[i] for i in range(size // 2) for _ in range(2)]
        return draw[:size]

    def target_from(self, data: list[list[int]]) -> list[int]:
        flat = [column[0] for column in data]
        if self.id == "Copy-v0":
            return flat
        if self.id == "RepeatCopy-v0":
            return flat + flat[::-1] + flat
        if self.id == "DuplicatedInput-v0":
            return flat[::2]
        if self.id == "Reverse-v0":
            return flat[::-1]
        carry, target = 0, []
        for digits in data:
            total = sum(digits) + carry
            target.append(total % self.base)
            carry = total // self.base
        if carry > 0:
            target.append(carry)
        return target

    @property
    def time_limit(self) -> int:
        if self.rows > 1:
            return 2 * len(self.input_data) + 4
        return len(self.input_data) + len(self.target) + 4

    # -- gym's AlgorithmicEnv
    def check_levelup(self):
        if self.episode_total_reward is None:
            return
        self.reward_shortfalls.append(self.episode_total_reward - len(self.target))
        self.reward_shortfalls = self.reward_shortfalls[-self.last:]
        if (len(self.reward_shortfalls) == self.last and min(self.reward_shortfalls) >= self.promotion
                and self.min_length < 30):
            self.min_length += 1
            self.reward_shortfalls = []

    def reset(self, noise: list[float]) -> int:
        self.check_levelup()
        self.time, self.write_head, self.episode_total_reward = 0, 0, 0.0
        self.head = [0, 0]
        size = math.floor(noise[0] * 3) + self.min_length
        cells = [min(math.floor(u * self.base), self.base - 1) for u in noise[1:]]
        draw = [cells[x * self.rows:(x + 1) * self.rows] for x in range(MAX_WIDTH)]
        self.input_data = self.input_from(draw, size)
        self.target = self.target_from(self.input_data)
        return self.observe()

    def observe(self) -> int:
        x, y = self.head
        if x < 0 or y < 0 or x >= len(self.input_data) or y >= self.rows:
            return self.base
        return self.input_data[x][y]

    def step(self, action: tuple[int, int, int]):
        move, write, predicted = action
        done, reward = False, 0.0
        self.time += 1
        if write == 1:
            correct = self.write_head < len(self.target) and predicted == self.target[self.write_head]
            reward = 1.0 if correct else -0.5
            done = not correct
            self.write_head += 1
            if self.write_head >= len(self.target):
                done = True
        dx, dy = {"left": (-1, 0), "right": (1, 0), "up": (0, -1), "down": (0, 1)}[self.moves[move]]
        self.head = [self.head[0] + dx, self.head[1] + dy]
        if self.time > self.time_limit:
            reward, done = -1.0, True
        self.episode_total_reward += reward
        return self.observe(), reward, done

    # -- gym's render(mode="ansi"), with its colours (gymnasium's colorize is gym's)
    def render(self, last_action, last_reward) -> str:
        from gymnasium.utils import colorize

        charmap = list(self.symbols) + [" "]

        def obs_at(x, y):
            if x < 0 or y < 0 or x >= len(self.input_data) or y >= self.rows:
                return charmap[self.base]
            return charmap[self.input_data[x][y]]

        def target_at(i):
            return " " if i < 0 or len(self.target) <= i else charmap[self.target[i]]

        inp = "Total length of input instance: %d, step: %d\n" % (len(self.input_data), self.time)
        out = inp + "=" * (len(inp) - 1) + "\n"
        x, y = self.head
        if self.rows == 1:
            x_str = "Observation Tape    : "
            for i in range(-2, len(self.input_data) + 2):
                x_str += colorize(obs_at(i, 0), "green", highlight=True) if i == x else obs_at(i, 0)
            x_str += "\n"
        else:
            label, x_str = "Observation Grid    : ", ""
            for j in range(-1, self.rows + 1):
                if j != -1:
                    x_str += " " * len(label)
                for i in range(-2, len(self.input_data) + 2):
                    x_str += colorize(obs_at(i, j), "green", highlight=True) if (i, j) == (x, y) else obs_at(i, j)
                x_str += "\n"
            x_str = label + x_str
        y_str, target_str = "Output Tape         : ", "Targets             : "
        for i in range(-2, len(self.target) + 2):
            target_str += target_at(i)
            if i < self.write_head - 1:
                y_str += target_at(i)
            elif i == self.write_head - 1:
                if last_action is not None and last_action[1] == 1:
                    color = "green" if last_action[2] == self.target[i] else "red"
                    y_str += colorize(charmap[last_action[2]], color, highlight=True)
                else:
                    y_str += target_at(i)
        out += x_str + y_str + "\n" + target_str + "\n\n"
        if last_action is None:
            return out + "\n" * 5
        move, write, pred = last_action
        out += "Current reward      :   %.3f\n" % last_reward
        out += "Cumulative reward   :   %.3f\n" % self.episode_total_reward
        out += "Action              :   Tuple(move over input: %s,\n" % self.moves[move]
        out += "                              write to the output tape: %s,\n" % (write == 1)
        out += "                              prediction: %s)\n" % charmap[pred]
        return out
