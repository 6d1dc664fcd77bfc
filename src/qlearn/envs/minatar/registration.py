"""The MinAtar ids `make` builds natively: the `minatar` package's Gymnasium ids, minimal action sets.

The package registers them with no time limit; a perfect Breakout paddle never loses, so qlearn
cuts episodes at 1,000 steps, as gymnax's MinAtar ports do (`max_episode_steps=None` removes it);
Freeway ends itself after 2,500 steps and has no other limit.
"""

from __future__ import annotations

from qlearn.envs.minatar.asterix import Asterix
from qlearn.envs.minatar.breakout import Breakout
from qlearn.envs.minatar.freeway import Freeway
from qlearn.envs.minatar.seaquest import Seaquest
from qlearn.envs.minatar.space_invaders import SpaceInvaders

MAX_EPISODE_STEPS = 1000
# id -> (constructor, the registered time limit)
MINATAR = {
    Asterix.game_id: (Asterix, MAX_EPISODE_STEPS),
    Breakout.game_id: (Breakout, MAX_EPISODE_STEPS),
    Freeway.game_id: (Freeway, None),
    Seaquest.game_id: (Seaquest, MAX_EPISODE_STEPS),
    SpaceInvaders.game_id: (SpaceInvaders, MAX_EPISODE_STEPS),
}
