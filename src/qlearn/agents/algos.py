"""The names of the learning rules, importable without JAX (the CLI and config validation read them)."""

TABULAR_RULES = ("q-learning", "sarsa", "expected-sarsa", "double-q")
DEEP_ALGOS = ("q-network", "dqn")
ALGOS = (*TABULAR_RULES, "random", *DEEP_ALGOS)
