"""Plots of the bandit floor's results (matplotlib, Agg): the A/B test against bandits.

The bandit core (`qlearn.bandits`) computes; drawing lives here, in the analysis wing.
"""

from __future__ import annotations

from typing import Any, Mapping, Optional

import numpy as np


def plot_versus(result: Mapping[str, Any], path=None, title: Optional[str] = None):
    """Cumulative pseudo-regret (expected clicks lost) of the A/B test and each bandit, per impression.

    result: the dict `qlearn.bandits.abtest.versus` returns. Saves to `path` when given; returns the matplotlib figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7, 4.2))
    for name, curve in result["curves"].items():
        curve = np.asarray(curve)
        stride = max(1, curve.size // 2000)
        steps = np.arange(1, curve.size + 1)[::stride]
        axes.plot(steps, curve[::stride], label=name, lw=2 if name == "A/B test" else 1.5,
                  ls="--" if name == "A/B test" else "-")
    tested = result["ab_test"].get("test_impressions")
    if tested and tested < result["horizon"]:
        axes.axvline(tested, color="grey", lw=0.8, ls=":")
        axes.annotate(" A/B test ends", (tested, 0), color="grey", fontsize=8, va="bottom")
    axes.set_xlabel("impressions")
    axes.set_ylabel("clicks lost to the best ad (pseudo-regret)")
    axes.set_title(title or f"A/B test vs bandits: {result['runs']} runs, click rates "
                            f"{', '.join(f'{r:g}' for r in result['rates'])}", fontsize=9)
    axes.legend()
    axes.grid(alpha=0.3)
    figure.tight_layout()
    if path is not None:
        figure.savefig(path, dpi=120)
        plt.close(figure)
    return figure
