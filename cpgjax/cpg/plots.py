"""Figures: a raster of a CPG run with its phase intervals shaded."""
from __future__ import annotations

import numpy as np

from .builder import CPG
from ..sim.engine import SimResult


def raster(res: SimResult, cpg: CPG, path: str, *, t_max: float | None = None, max_pfn: int = 4000) -> None:
    """Write a raster plot (NPG, PFN, IN, motor pool; phase intervals shaded) to ``path`` (PNG/PDF/SVG).

    ``max_pfn``: at most this many PFN (and IN) neurons are drawn, every k-th one, so a large network stays
    legible and quick to draw; ``t_max``: the end of the time axis (ms, default the whole run)."""
    if not (isinstance(max_pfn, (int, np.integer)) and max_pfn >= 1):
        raise ValueError(f"max_pfn {max_pfn!r}: expected an integer >= 1 neurons to draw")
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
        a, b = cpg.net.populations[pop]
        if pop in ("pfn", "in") and b - a > max_pfn:
            stride = -(-(b - a) // max_pfn)  # every stride-th neuron: at most max_pfn rows
            m &= (s - a) % stride == 0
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
    measured = [f"{np.mean(i[:, 1] - i[:, 0]):.0f}" if len(i) else "-" for i in iv]
    fig.suptitle(f"cpgjax CPG: {cpg.config.n_phases} phases, measured [{', '.join(measured)}] ms (configured "
                 f"{list(cpg.config.phase_durations)}), {cpg.net.n} neurons, {cpg.net.n_synapses} synapses "
                 "(shaded: active phases)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def learned_pattern(path: str, desired: list, actual: list, *, title: str = "", cycle_ms: float | None = None) -> None:
    """The paper's Fig. 3: one cycle of one target, desired spikes red, learned (actual) spikes blue.
    ``desired``, ``actual``: per neuron, spike times (ms from the cycle's time 0)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 0.6 + 0.02 * len(desired) + 2.4))
    for i, (d, a) in enumerate(zip(desired, actual)):
        ax.plot(d, np.full(len(d), i), "o", ms=4, mfc="none", color="tab:red", lw=0)
        ax.plot(a, np.full(len(a), i), ".", ms=3, color="tab:blue")
    ax.plot([], [], "o", mfc="none", color="tab:red", label="desired")
    ax.plot([], [], ".", color="tab:blue", label="learned (full network)")
    ax.set_xlabel("time from the cycle's first H0 spike (ms)")
    ax.set_ylabel("motor neuron")
    if cycle_ms:
        ax.set_xlim(0, cycle_ms)
    ax.set_ylim(-1, len(desired))
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def speed_modulation(path: str, runs: list, *, desired=None, ref_cycle_ms: float | None = None) -> None:
    """The paper's Fig. 4: motor rasters of the same trained CPG at several tonic rates, cycle boundaries
    marked. ``runs``: list of ``(label, neurons, times_ms, cycle_onsets_ms)``, each optionally with a fifth
    item, the times (ms) at which the tonic rate changed (drawn red). The runs without a change stand side by
    side, each run with a change below them at full width. ``desired``: per motor neuron, its desired spike
    times (ms in the trained cycle of ``ref_cycle_ms``), drawn in every complete cycle of every run
    time-normalised onto that cycle's length (open red circles; the spikes obtained: blue ticks), so a pattern
    that holds at a rate shows its ticks in the circles; in a cycle with a rate change, at the pace of the cycle
    before up to the change and at the pace that fills the rest of the cycle after it."""
    plt = _plt()
    steady = [r for r in runs if len(r) < 5 or not len(r[4])]
    switched = [r for r in runs if len(r) >= 5 and len(r[4])]
    cols = max(1, len(steady))
    fig = plt.figure(figsize=(5.2 * cols, 2.6 * (1 + len(switched))))
    gs = fig.add_gridspec(1 + len(switched), cols)
    axes = [fig.add_subplot(gs[0, j]) for j in range(len(steady))] + \
        [fig.add_subplot(gs[1 + j, :]) for j in range(len(switched))]
    for ax, (label, nn, tt, on, *switch) in zip(axes, steady + switched):
        if desired is not None and ref_cycle_ms:
            sw = np.asarray(switch[0] if switch else (), np.float64)
            for c, (a, b) in enumerate(zip(on[:-1], on[1:])):
                inside = sw[(sw > a) & (sw < b)]
                s1 = (on[c] - on[c - 1]) / ref_cycle_ms if c > 0 else (b - a) / ref_cycle_ms
                for i, ts in enumerate(desired):
                    u = np.asarray(ts, np.float64)
                    if inside.size:  # a cycle with a rate change: the old pace up to it, the new one after
                        t_sw = float(inside[0])
                        u_sw = (t_sw - a) / s1
                        s2 = (b - t_sw) / (ref_cycle_ms - u_sw) if ref_cycle_ms > u_sw else s1
                        x = np.where(u < u_sw, a + u * s1, t_sw + (u - u_sw) * s2)
                    else:
                        x = a + u * (b - a) / ref_cycle_ms
                    ax.plot(x, np.full(x.size, i), "o", ms=3.5, mfc="none", mec="tab:red", mew=0.7)
        ax.plot(tt, nn, "|", ms=3, color="tab:blue")
        for t in on:
            ax.axvline(t, color="k", lw=0.8, ls="--")
        for t in (switch[0] if switch else ()):
            ax.axvline(t, color="tab:red", lw=1.5)
        ax.set_ylabel("motor neuron")
        ax.set_xlabel("time (ms)")
        ax.set_title(label, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def training_curves(path: str, history: dict) -> None:
    """Share of neurons with the right count, mean shift and stopped targets per epoch."""
    plt = _plt()
    e = np.asarray(history.get("epoch", []))
    fig, axes = plt.subplots(1, 3, figsize=(12, 3))
    for ax, key, label in zip(axes, ("share_neurons_right", "mean_shift_ms", "share_stopped"),
                              ("neurons with the right count", "mean spike shift (ms)", "targets stopped")):
        ax.plot(e, history.get(key, []), lw=1)
        ax.set_xlabel("epoch")
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
    if np.any(np.asarray(history.get("mean_shift_ms", []), float) > 0):
        axes[1].set_yscale("log")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

