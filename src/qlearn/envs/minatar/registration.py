"""The MinAtar ids `make` builds natively: the `minatar` package's Gymnasium ids, minimal action sets.

The package registers them with no time limit; a perfect Breakout paddle never loses, so qlearn
cuts episodes at 1,000 steps, as gymnax's MinAtar ports do (`max_episode_steps=None` removes it).
"""

from __future__ import annotations

from qlearn.envs.minatar.breakout import Breakout

MAX_EPISODE_STEPS = 1000
# id -> (constructor, the registered time limit)
MINATAR = {
    Breakout.game_id: (Breakout, MAX_EPISODE_STEPS),
}
