"""MinAtar (Young & Tian 2019): five small Atari games on a 10x10 grid, as native JAX envs.

A port of the `minatar` package's games into qlearn's env protocol (pre-drawn uniforms, auto-reset),
with its sticky actions and difficulty ramp; `tests/envs/test_minatar.py` steps each beside the
package from the same state on the same random outcomes.
"""
