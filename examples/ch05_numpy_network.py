"""Chapter 5: the two-layer network in NumPy with backpropagation by hand, beside qlearn's network.

The book's network (no biases): h = x w1, h_relu = max(h, 0), y_pred = h_relu w2, loss
sum((y_pred - y)^2), gradients by hand (grad_y_pred = 2 (y_pred - y), ...), then
w -= learning_rate * grad. qlearn's `qlearn.agents.networks.MLP` with one hidden layer is the same
function once its biases are zero, so this script trains it the same way: the same data, the same
starting weights, the same learning rate, plain SGD (`optax.sgd`) on the same sum-of-squares loss,
with the biases held at zero (`optax.set_to_zero` on them: the book's layers have none). The two
give the same losses and weights, step by step, up to float32 rounding.

    python examples/ch05_numpy_network.py [--quick] [--steps N]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

# The sizes and learning rate of this page's run (small enough to be quick on a CPU; loss falls
# from tens of millions to well under 1 in 500 steps).
N, D_IN, HIDDEN, D_OUT = 64, 1000, 100, 10
LEARNING_RATE = 1e-6


@dataclasses.dataclass
class Problem:
    """Random data and starting weights (float32, the precision qlearn's networks compute in).

    Attributes: x [N, D_IN], y [N, D_OUT], w1 [D_IN, HIDDEN], w2 [HIDDEN, D_OUT].
    """

    x: np.ndarray
    y: np.ndarray
    w1: np.ndarray
    w2: np.ndarray


def make_problem(seed: int = 0, n: int = N, d_in: int = D_IN, hidden: int = HIDDEN, d_out: int = D_OUT) -> Problem:
    """The book's `np.random.randn` data and weights, drawn from a seeded generator."""
    rng = np.random.RandomState(seed)
    x, y = rng.randn(n, d_in), rng.randn(n, d_out)
    w1, w2 = rng.randn(d_in, hidden), rng.randn(hidden, d_out)
    return Problem(*(a.astype(np.float32) for a in (x, y, w1, w2)))


def numpy_network(problem: Problem, steps: int, learning_rate: float = LEARNING_RATE):
    """The book's loop: forward pass, loss, backprop by hand, gradient step.

    Returns (losses [steps], w1, w2): the loss before each step and the final weights.
    """
    x, y = problem.x, problem.y
    w1, w2 = problem.w1.copy(), problem.w2.copy()
    lr = np.float32(learning_rate)
    losses = []
    for _ in range(steps):
        h = x.dot(w1)
        h_relu = np.maximum(h, 0)
        y_pred = h_relu.dot(w2)
        losses.append(float(np.square(y_pred - y).sum()))
        grad_y_pred = 2.0 * (y_pred - y)
        grad_w2 = h_relu.T.dot(grad_y_pred)
        grad_h_relu = grad_y_pred.dot(w2.T)
        grad_h = grad_h_relu.copy()
        grad_h[h < 0] = 0
        grad_w1 = x.T.dot(grad_h)
        w1 -= lr * grad_w1
        w2 -= lr * grad_w2
    return np.asarray(losses), w1, w2


def qlearn_network(problem: Problem, steps: int, learning_rate: float = LEARNING_RATE):
    """qlearn's MLP (one hidden ReLU layer) from the same weights, SGD on the same loss.

    Returns (losses [steps], w1, w2) as `numpy_network` does; the biases stay exactly zero.
    """
    import jax
    import jax.numpy as jnp
    import optax

    from qlearn.agents.networks import MLP

    network = MLP(n_actions=problem.y.shape[1], hidden=(problem.w1.shape[1],))
    x, y = jnp.asarray(problem.x), jnp.asarray(problem.y)
    params = network.init(jax.random.key(0), x)
    # Flax names the layers Dense_0 (hidden) and Dense_1 (output); a Dense kernel is [in, out], as w1 and w2.
    params = {"params": {"Dense_0": {"kernel": jnp.asarray(problem.w1), "bias": jnp.zeros(problem.w1.shape[1])},
                         "Dense_1": {"kernel": jnp.asarray(problem.w2), "bias": jnp.zeros(problem.w2.shape[1])}}}
    labels = jax.tree_util.tree_map_with_path(lambda path, _: "frozen" if path[-1].key == "bias" else "sgd", params)
    optimizer = optax.multi_transform({"sgd": optax.sgd(learning_rate), "frozen": optax.set_to_zero()}, labels)

    def loss_fn(params):
        return jnp.square(network.apply(params, x) - y).sum()

    def step(carry, _):
        params, opt_state = carry
        loss, grads = jax.value_and_grad(loss_fn)(params)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), loss

    (params, _), losses = jax.jit(lambda p: jax.lax.scan(step, (p, optimizer.init(p)), None, length=steps))(params)
    layers = params["params"]
    assert not np.any(np.asarray(layers["Dense_0"]["bias"])) and not np.any(np.asarray(layers["Dense_1"]["bias"]))
    return np.asarray(losses), np.asarray(layers["Dense_0"]["kernel"]), np.asarray(layers["Dense_1"]["kernel"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--quick", action="store_true", help="50 steps")
    args = parser.parse_args()
    steps = 50 if args.quick else args.steps
    problem = make_problem()
    by_hand, w1, w2 = numpy_network(problem, steps)
    by_qlearn, v1, v2 = qlearn_network(problem, steps)
    print(f"{'step':>6}{'NumPy loss':>16}{'qlearn loss':>16}{'relative difference':>22}")
    for t in sorted({0, 1, 2, 5, 10, 20, 50, 100, 200, steps - 1} & set(range(steps))):
        print(f"{t:>6}{by_hand[t]:>16.6g}{by_qlearn[t]:>16.6g}{abs(by_hand[t] - by_qlearn[t]) / by_hand[t]:>22.1e}")
    print(f"max |w1 difference| {np.abs(w1 - v1).max():.2e} (weights up to {np.abs(w1).max():.2f}), "
          f"max |w2 difference| {np.abs(w2 - v2).max():.2e} (weights up to {np.abs(w2).max():.2f})")


if __name__ == "__main__":
    main()
