"""The names of the learning rules and their choices, importable without JAX or NumPy (the CLI and
config validation read them)."""

TABULAR_RULES = ("q-learning", "sarsa", "expected-sarsa", "double-q")
DEEP_ALGOS = ("q-network", "dqn", "pqn")
ALGOS = (*TABULAR_RULES, "random", *DEEP_ALGOS)
EXPLORATIONS = ("epsilon-greedy", "boltzmann", "greedy")
TIE_BREAKS = ("random", "first")
# A tabular agent's Q-table precision: float32, or float64 as NumPy's `np.zeros` table (the book's).
Q_DTYPES = ("float32", "float64")
