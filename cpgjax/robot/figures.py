"""Figures of the robot side: the paper's Fig. 6 for a learned gait."""
from __future__ import annotations

import numpy as np

from ..cpg.plots import _plt
from . import allbot


def walk_figure(path: str, walks: dict, *, seconds: float = 3.0, tick_ms: float = allbot.SERVO_FRAME_MS,
                dpi: int = 70) -> None:
    """The paper's Fig. 6 for a learned gait: per run (``{title: NetworkWalk}``, one column each) the motor raster
    (8 joints x N neurons) over the first ``seconds``, and each joint's decoded angle (raw and smoothed) beside
    the gait's at the CPG's phase."""
    plt = _plt()
    cols = len(walks)
    fig, ax = plt.subplots(9, cols, figsize=(6 * cols, 14), sharex="col", squeeze=False,
                           gridspec_kw={"height_ratios": [3] + [1] * 8})
    for c, (title, w) in enumerate(walks.items()):
        m = (w.times_ms > 0) & (w.times_ms <= 1000 * seconds)
        ax[0, c].plot(w.times_ms[m] / 1000, w.neurons[m], "|", color="k", ms=1.2, mew=0.3)
        ax[0, c].set_title(title)
        ax[0, c].set_ylabel("motor neuron")
        n = int(1000 * seconds / tick_ms)
        t = (np.arange(n) + 1) * tick_ms / 1000
        for j in range(8):
            a = ax[1 + j, c]
            a.plot(t, w.wanted[:n, j], color="tab:gray", lw=2, label="gait")
            a.plot(t, w.raw[:n, j], color="tab:blue", lw=0.6, label="decoded")
            a.plot(t, w.commands[:n, j], color="tab:red", lw=1, label="decoded, smoothed")
            a.set_ylabel(allbot.SERVO_NAMES[j].replace("_", " "), fontsize=7)
            a.set_ylim(0, 110)
        ax[1, c].legend(fontsize=7, ncol=3, loc="upper right")
        ax[-1, c].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
