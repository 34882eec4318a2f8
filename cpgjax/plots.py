"""Figures: a raster of a CPG run with its phase intervals shaded."""
from __future__ import annotations

import numpy as np

from .cpg import CPG
from .engine import SimResult


def raster(res: SimResult, cpg: CPG, path: str, *, t_max: float | None = None, max_pfn: int = 4000) -> None:
    """Write a raster plot (NPG, PFN, IN, motor pool; phase intervals shaded) to ``path`` (PNG/PDF/SVG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .analysis import phase_intervals

    t_max = t_max or res.t_sim
    groups = [("npg", "NPG (H, I, T, Q per module)", "k")]
    if cpg.config.pfn_size:
        groups += [("pfn", "PFN", "tab:blue"), ("in", "IN", "tab:gray")]
    if cpg.config.n_motor:
        groups += [("motor", "motor pool", "tab:red")]
    fig, axes = plt.subplots(len(groups), 1, figsize=(11, 2.2 * len(groups)), sharex=True,
                             gridspec_kw={"height_ratios": [1] + [2] * (len(groups) - 1)})
    axes = np.atleast_1d(axes)
    iv = phase_intervals(res, cpg)
    colors = plt.cm.tab10(np.arange(cpg.config.n_phases) % 10)
    for ax, (pop, label, color) in zip(axes, groups):
        s, t = res.of(pop)
        m = t <= t_max
        a, _ = cpg.net.populations[pop]
        ax.plot(t[m], s[m] - a, "|", ms=2 if pop == "npg" else 1, color=color, alpha=0.7)
        for k, ivk in enumerate(iv):
            for lo, hi in ivk:
                if lo < t_max:
                    ax.axvspan(lo, min(hi, t_max), color=colors[k], alpha=0.12, lw=0)
        ax.set_ylabel(label, fontsize=8)
        if not m.any():
            note = "no spikes (untrained PFN->motor weights)" if pop == "motor" else "no spikes"
            ax.text(0.5, 0.5, note, transform=ax.transAxes, ha="center", va="center", color="0.4")
    axes[-1].set_xlabel("time (ms)")
    axes[-1].set_xlim(0, t_max)
    fig.suptitle(f"cpgjax CPG: {cpg.config.n_phases} phases {list(cpg.config.phase_durations)} ms, "
                 f"{cpg.net.n} neurons, {cpg.net.n_synapses} synapses (shaded: active phases)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
