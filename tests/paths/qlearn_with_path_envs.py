"""The `qlearn` command with the grid's tiny test envs registered (`path_envs`): what a user's own
`gymnasium.register` does before they call qlearn. Run it as `python qlearn_with_path_envs.py ARGS`."""

import path_envs

path_envs.register()

from qlearn.cli import main  # noqa: E402  (after the envs are registered)

main()
