"""A Keras 3 model as a qlearn Q-network (the optional extra `pip install 'qlearn[keras]'`).

The model runs on Keras's JAX backend through `model.stateless_call`, so it is one more pure
function inside the compiled, vmapped training loop; its weights are the pytree

    params = (trainable, non_trainable)   # two lists of arrays, in the model's variable order

Three things a plain `stateless_call` wrapper gets wrong, and how this one does them:

- **Every seed its own initial weights.** Keras draws a model's weights once, when it is built,
  from initializers seeded at construction; `init(key, obs)` returning those would start every lane
  from the same network. `init` instead draws each variable again from the layer's own initializer
  (the `<name>_initializer` attribute beside a `<name>` variable: `kernel_initializer`,
  `bias_initializer`, `gamma_initializer`, ...), seeded by a `keras.random.SeedGenerator` whose
  state comes from the lane's JAX key through a `keras.StatelessScope` (Keras's documented way of
  running seeded random ops under `jax.jit`). Initializers without a seed (zeros, ones, constants)
  keep the value Keras built, which is the same for every seed anyway. A trainable variable whose
  initializer cannot be found is refused, unless `reinit=False` starts every lane from the model's
  current weights (e.g. pretrained ones).
- **Non-trainable variables stay put.** They are read through `jax.lax.stop_gradient`, and
  `trainable_mask` tells the agent's optimiser to leave them out (`optax.multi_transform` with
  `set_to_zero`), so no optimiser (weight decay included) can move them.
- **Inference mode.** The model runs with `training=False`: dropout is off and a BatchNormalization
  layer normalises with its moving statistics, which are non-trainable and so stay as built (qlearn
  does not thread Keras's state updates through the loop).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from qlearn.errors import QlearnError

INSTALL_HINT = "pip install 'qlearn[keras]'"


def _import_keras():
    """The keras module on its JAX backend, or a one-sentence QlearnError."""
    try:
        import keras
    except ImportError:
        raise QlearnError(f"KerasQNetwork needs Keras 3, which is not installed; {INSTALL_HINT}.") from None
    backend = keras.backend.backend()
    if backend != "jax":
        raise QlearnError(f"Keras runs on its {backend!r} backend but qlearn compiles with JAX; set "
                          "os.environ['KERAS_BACKEND'] = 'jax' before keras is first imported.")
    return keras


def _walk_layers(layer):
    """`layer` and every layer inside it (Sequential, functional and nested models), once each."""
    seen, stack = set(), [layer]
    while stack:
        current = stack.pop()
        if id(current) in seen:
            continue
        seen.add(id(current))
        yield current
        stack.extend(getattr(current, "layers", ()) or ())


def _initializers_by_variable(keras, model) -> dict[int, object]:
    """id(variable) -> the initializer its layer holds as `<name>_initializer` beside `<name>`."""
    found = {}
    for layer in _walk_layers(model):
        for attribute, initializer in vars(layer).items():
            if not attribute.endswith("_initializer") or not isinstance(initializer, keras.initializers.Initializer):
                continue
            stem = attribute[: -len("_initializer")]
            for name in (stem, f"_{stem}"):
                variable = getattr(layer, name, None)
                if isinstance(variable, keras.Variable):
                    found.setdefault(id(variable), initializer)
    return found


def _is_random(initializer) -> bool:
    """Whether an initializer draws random numbers (Keras's random ones take a `seed`)."""
    return "seed" in initializer.get_config()


class KerasQNetwork:
    """A Keras 3 model as a Q-network with Flax's `init` / `apply`, run by `stateless_call`.

    Keras must use its JAX backend: `os.environ["KERAS_BACKEND"] = "jax"` before keras is first
    imported. See the module docstring for how seeds, non-trainable weights and inference mode work.

    Args:
        model: a `keras.Model` (built or not) mapping [B, *obs_shape] float32 (one-hot for discrete
            states) to [B, n_actions] Q-values.
        reinit: draw every lane's initial weights from the layers' initializers and the lane's key
            (the default); False starts every lane from the model's current weights.
    """

    def __init__(self, model, reinit: bool = True):
        self._keras = _import_keras()
        if not isinstance(model, self._keras.Model):
            raise QlearnError(f"KerasQNetwork needs a keras.Model, got {type(model).__name__}; e.g. "
                              "keras.Sequential([keras.Input((4,)), keras.layers.Dense(2)]).")
        self.model = model
        self.reinit = bool(reinit)
        self._draws = None  # [(index, initializer re-seeded by the generator)] once built
        self._seeds = None  # the SeedGenerator the re-seeded initializers draw from

    def _build(self, obs_shape) -> None:
        """Build the model (eagerly, even when called under a trace) and find its initializers."""
        keras = self._keras
        with jax.ensure_compile_time_eval():
            if not self.model.built:
                self.model.build(tuple(obs_shape))
            if self._seeds is not None or not self.reinit:
                return
            self._seeds = keras.random.SeedGenerator(0, name="qlearn_init_seeds")
        found = _initializers_by_variable(keras, self.model)
        draws = []
        for index, variable in enumerate(self.model.trainable_variables):
            initializer = found.get(id(variable))
            if initializer is None:
                self._seeds = None
                raise QlearnError(
                    f"KerasQNetwork cannot find the initializer of trainable variable {variable.path!r} (its layer "
                    "has no `<name>_initializer` attribute), so it cannot draw it per seed; store the initializer "
                    "as such an attribute, or pass reinit=False to start every seed from the model's weights.")
            if _is_random(initializer):
                config = {**initializer.get_config(), "seed": self._seeds}
                draws.append((index, type(initializer).from_config(config)))
        self._draws = draws

    def init(self, key: jax.Array, obs: jax.Array):
        """(trainable, non_trainable) initial weights: random ones drawn from `key` (see `reinit`).

        `obs` [B, *obs_shape] only gives the input shape. Traceable: the loop calls it under
        `jax.jit(jax.vmap(...))` over the lanes' keys.
        """
        self._build(obs.shape)
        trainable = [jnp.asarray(v.value) for v in self.model.trainable_variables]
        non_trainable = [jnp.asarray(v.value) for v in self.model.non_trainable_variables]
        if self.reinit and self._draws:
            # The generator's state is two uint32 (a raw threefry key); the lane's key draws them.
            seed_state = jax.random.bits(key, (2,), jnp.uint32)
            variables = self.model.trainable_variables
            with self._keras.StatelessScope(state_mapping=[(self._seeds.state, seed_state)]):
                for index, initializer in self._draws:
                    variable = variables[index]
                    trainable[index] = jnp.asarray(initializer(variable.shape, dtype=variable.dtype))
        return (trainable, non_trainable)

    def apply(self, params, obs: jax.Array) -> jax.Array:
        """[B, n_actions] Q-values of `obs` [B, *obs_shape] (inference mode; non-trainables frozen)."""
        trainable, non_trainable = params
        non_trainable = jax.lax.stop_gradient(non_trainable)
        q, _ = self.model.stateless_call(trainable, non_trainable, obs, training=False)
        return q

    def trainable_mask(self, params):
        """The params pytree as bools: True where the optimiser may update (the trainable part)."""
        trainable, non_trainable = params
        return ([True] * len(trainable), [False] * len(non_trainable))

    def __repr__(self) -> str:
        return f"KerasQNetwork({self.model.name!r})"
