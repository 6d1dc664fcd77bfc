"""How a wrapper bins an env's Box observations and actions, read off its `EnvSpec` alone, so that
the native wrappers (`qlearn.envs.wrappers`) and the Gymnasium ones (`qlearn.envs.host_wrappers`)
give `--discretize` and `--discrete-actions` one meaning; every refusal is one sentence."""

from __future__ import annotations

import numbers

import numpy as np

from qlearn.errors import QlearnError


def box_dims(spec, name: str) -> int:
    """The length of the env's 1-D Box observation, else a QlearnError."""
    if spec.is_tabular or len(spec.obs_shape) != 1:
        shape = "discrete states" if spec.is_tabular else f"observations of shape {spec.obs_shape}"
        raise QlearnError(f"{name}({spec.id}) needs 1-D Box observations, but the env has {shape}; "
                          "use it on CartPole, MountainCar, Acrobot or Pendulum.")
    return spec.obs_shape[0]


def per_dim(name: str, value, dims: int, default) -> np.ndarray:
    """`value` (a number, or a list with None for "the default") as a float64 [dims] array."""
    default = np.full(dims, np.nan) if default is None else np.asarray(default, np.float64)
    if value is None:
        return default.copy()
    values = [value] * dims if isinstance(value, numbers.Real) else list(value)
    if len(values) != dims or any(v is not None and not isinstance(v, numbers.Real) for v in values):
        raise QlearnError(f"{name}={value!r} is not allowed; give a number or {dims} numbers (None keeps the "
                          "observation space's bound).")
    return np.asarray([default[i] if v is None else float(v) for i, v in enumerate(values)])


def observation_bins(spec, bins, low=None, high=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bins [d] int64, low [d] float64, high [d] float64) of `discretize` on an env of `spec`,
    checked: positive bin counts, finite bounds (given, or the observation space's), low < high."""
    dims = box_dims(spec, "discretize")
    bins_list = [bins] * dims if isinstance(bins, numbers.Integral) else list(bins)
    if len(bins_list) != dims or any(isinstance(b, bool) or not isinstance(b, numbers.Integral) or b < 1
                                     for b in bins_list):
        raise QlearnError(f"bins={bins!r} is not allowed for {spec.id}'s {dims} observation dimensions; "
                          f"give a positive int or {dims} of them, e.g. bins={[6] * dims}.")
    low, high = per_dim("low", low, dims, spec.obs_low), per_dim("high", high, dims, spec.obs_high)
    unbounded = [i for i in range(dims) if not (np.isfinite(low[i]) and np.isfinite(high[i]))]
    if unbounded:
        raise QlearnError(
            f"discretize({spec.id}) needs finite bounds, but dimension(s) {unbounded} are unbounded; "
            f"give low= and high= (a list with None keeps a finite bound), e.g. for CartPole "
            "low=[-2.4, -3.0, -0.21, -3.5], high=[2.4, 3.0, 0.21, 3.5].")
    if not (low < high).all():
        raise QlearnError(f"discretize({spec.id}) got low={low.tolist()} and high={high.tolist()}; "
                          "each low must be below its high.")
    return np.asarray(bins_list, np.int64), low, high


def row_major_strides(bins: np.ndarray) -> np.ndarray:
    """int32 [d] strides of a row-major index over `bins` (as `np.ravel_multi_index`: the last
    dimension varies fastest)."""
    return np.concatenate([np.cumprod(bins[::-1])[::-1][1:], [1]]).astype(np.int32)


def bin_indices(obs, bins: np.ndarray, low: np.ndarray, high: np.ndarray, xp=np):
    """int32 [d] bin of each dimension of `obs` [d] (values outside [low, high] go to the end
    bins), in float32 arithmetic with `xp` (numpy on the host, jax.numpy inside a compiled step),
    so a native and a Gymnasium env bin an observation alike."""
    scaled = (obs - low.astype(np.float32)) / (high - low).astype(np.float32)
    index = xp.floor(scaled * bins.astype(np.float32)).astype(xp.int32)
    return xp.clip(index, 0, bins.astype(np.int32) - 1)


def continuous_action_refusal(spec, who: str) -> QlearnError:
    """The sentence for `who` (an algo, or `--discrete-actions`) meeting the continuous actions of
    `spec`: one dimension can be binned with --discrete-actions N, more cannot."""
    shape = tuple(spec.action_shape)
    if int(np.prod(shape)) == 1:
        return QlearnError(
            f"{spec.id} has a continuous action space (a Box of shape {shape}) and {who} picks one of finitely "
            "many actions; bin it into N evenly spaced actions with --discrete-actions N, e.g. --discrete-actions 5 "
            "(in Python wrappers=[{'kind': 'discrete_actions', 'n': 5}]).")
    return QlearnError(
        f"{spec.id} has a {int(np.prod(shape))}-dimensional continuous action space (a Box of shape {shape}), which "
        f"{who} cannot use; train it with --algo td3 or --algo sac, which act in a Box of any dimension "
        "(--discrete-actions bins only a one-dimensional action).")


def action_levels(spec, n) -> np.ndarray:
    """[n, *action_shape] float32: the action each index of `discrete_actions(env, n)` stands for,
    `np.linspace(action_low, action_high, n)` (Pendulum, n=5: torques -2, -1, 0, 1, 2)."""
    if spec.n_actions is not None or not spec.action_shape:
        raise QlearnError(f"discrete_actions got {spec.id}, whose actions are already discrete; it takes an env "
                          "with continuous actions such as qlearn.make('Pendulum-v1').")
    if int(np.prod(spec.action_shape)) != 1:
        raise continuous_action_refusal(spec, "discrete_actions")
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 2:
        raise QlearnError(f"n={n!r} is not allowed; give at least 2 action levels, e.g. n=5.")
    if not (np.isfinite(spec.action_low).all() and np.isfinite(spec.action_high).all()):
        raise QlearnError(f"discrete_actions({spec.id}) needs a bounded action space, but its bounds are "
                          f"{list(spec.action_low)} to {list(spec.action_high)}; it cannot space levels between them.")
    levels = np.linspace(spec.action_low, spec.action_high, int(n)).reshape(int(n), *spec.action_shape)
    return levels.astype(np.float32)
