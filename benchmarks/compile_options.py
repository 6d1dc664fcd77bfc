"""XLA options per program: compile seconds, seconds per call and whether the bytes stay the same.

For each compiled program of a 1-seed CartPole DQN run (the lanes' start, the training chunk, the
greedy evaluations during training, the final evaluation) it compiles the one lowered program under XLA's default
options and under each candidate, then times calls and compares every output's bytes with the
default's. A lower optimisation level pays where the compile seconds it saves exceed what the
slower calls cost over a run; one that changes the bytes is not used silently. The choice made
from it is `qlearn.cache.programs.light_compiler_options` (see ARCHITECTURE.md).

    python benchmarks/compile_options.py [--calls 10]      (no cache: QLEARN_NO_CACHE is set here)
"""

from __future__ import annotations

import argparse
import os
import time

os.environ["QLEARN_NO_CACHE"] = "1"  # every compile below is a real one

CANDIDATES = {"default": None, "O1": {"xla_backend_optimization_level": 1},
              "O0": {"xla_backend_optimization_level": 0}}


def cartpole_programs() -> dict:
    """{name: (function, example arguments)} of a 1-seed CartPole DQN run's programs."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import qlearn
    from qlearn.evaluation import evaluation_program, rollouts
    from qlearn.training.build import prepare
    from qlearn.training.chunks import make_chunk, place_lanes
    from qlearn.training.kinds import kind_of
    from qlearn.training.lanes import init_lane, initial_lanes, lane_keys

    config = qlearn.TrainConfig(env="CartPole-v1", algo="dqn", seeds=1)
    env, _, agents = prepare(config, None, None, None)
    kind = kind_of(config)
    lanes = place_lanes(initial_lanes(config, env, agents, kind))
    params = env.default_params
    chunk = make_chunk(env, agents[0], kind, config.episodes, kind.chunk_length(config), config.steps)
    greedy = jax.vmap(lambda s, k: rollouts(env, agents[0], s, params, k, config.solve_episodes)["return"])
    keys = lane_keys(config, 1)
    start = jax.vmap(lambda k: init_lane(env, agents[0], kind, params, k, config.episodes))
    return {"start_lanes": (start, (keys,)),
            "chunk": (chunk, (lanes, params, jnp.int32(1))),
            "greedy_evaluations": (greedy, (lanes.agent, jax.random.split(jax.random.key(0), 1))),
            "evaluation": (evaluation_program(env, agents[0], params, 1, config.eval_episodes, 1000, False),
                           (lanes.agent, np.int32(0)))}


def output_bytes(out) -> bytes:
    import jax
    import numpy as np

    return b"".join(np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
                    .tobytes() for x in jax.tree.leaves(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=10, help="calls timed per compiled program")
    args = parser.parse_args()
    import jax

    print(f"load average {os.getloadavg()[0]:.1f}; {jax.device_count()} devices")
    print(f"{'program':<20}{'options':<9}{'compile s':>10}{'s/call':>9}  same bytes")
    for name, (fun, example) in cartpole_programs().items():
        lowered = jax.jit(fun).lower(*example)
        reference = None
        for label, options in CANDIDATES.items():
            started = time.perf_counter()
            compiled = lowered.compile(options)
            compile_seconds = time.perf_counter() - started
            out = jax.block_until_ready(compiled(*example))
            started = time.perf_counter()
            for _ in range(args.calls):
                jax.block_until_ready(compiled(*example))
            per_call = (time.perf_counter() - started) / args.calls
            reference = output_bytes(out) if reference is None else reference
            print(f"{name:<20}{label:<9}{compile_seconds:>10.2f}{per_call:>9.3f}  {output_bytes(out) == reference}",
                  flush=True)


if __name__ == "__main__":
    main()
