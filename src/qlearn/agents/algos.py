"""The names of the learning rules and their choices, importable without JAX or NumPy (the CLI and
config validation read them)."""

TABULAR_RULES = ("q-learning", "sarsa", "expected-sarsa", "double-q")
# Continuous-action actor-critics (TD3, SAC): deep agents of a kind of their own (training/kinds.py).
CONTINUOUS_ALGOS = ("td3", "sac")
DEEP_ALGOS = ("q-network", "dqn", "pqn", *CONTINUOUS_ALGOS)
ALGOS = (*TABULAR_RULES, "random", *DEEP_ALGOS)
EXPLORATIONS = ("epsilon-greedy", "boltzmann", "greedy")
TIE_BREAKS = ("random", "first")
# A tabular agent's Q-table precision: float32, or float64 as NumPy's `np.zeros` table (the book's).
Q_DTYPES = ("float32", "float64")
