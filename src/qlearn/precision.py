"""The precision a run's programs trace and run at: float64 Q-tables need JAX's x64 mode.

JAX makes no float64 array unless x64 is on, and an array made under it is cast back to float32
by any operation outside it. So a float64 run turns x64 on around exactly its own programs, with
the scoped, thread-local `jax.enable_x64` (a background thread enters it again), never with the
process-wide flag: a user's other computations keep JAX's defaults. Inside the scope every dtype
the loops use is explicit (metrics, counters, uniforms: float32 / int32), so only the Q-table and
its TD update are float64.
"""

from __future__ import annotations

import contextlib


def q_precision(owner):
    """A context manager under which the programs of `owner` (a `TrainConfig` or an agent) trace
    and run: `jax.enable_x64(True)` for a float64 Q-table, else one that changes nothing (float32
    tables, deep and random agents)."""
    if getattr(owner, "q_dtype", "float32") != "float64":
        return contextlib.nullcontext()
    import jax

    return jax.enable_x64(True)
