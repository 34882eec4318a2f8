"""What "learned" means, in the real network: a continuous run of the full CPG (every neuron, the engine)
with the trained weights put in through ``build_cpg(cfg, motor_weights=...)``.

Several targets' pools are placed side by side in one motor pool (``neurons_per_joint = sum of their
sizes``): the motor pool feeds nothing back, so each pool's spikes are those of a network holding only it,
and one engine run serves up to ``group_neurons`` motor neurons. Time 0 of cycle c is the stamp of the
first H0 spike of that cycle in the same run. A target is learned when, in every judged cycle, every
neuron has the desired spike count and the mean spike shift is within ``tol_ms``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..cpg import analysis
from ..cpg.analysis import phase_markers
from . import metrics as M
from ..cpg.builder import CPGConfig, build_cpg, check_instance_seeds
from ..sim.engine import Simulator, stamps_of
from ..sim.inputs import RateSchedule
from .targets import Targets


class Evaluation(NamedTuple):
    errors: list  # [target][cycle] PoolErrors
    cycles: np.ndarray  # judged cycle indices of the run
    onsets_ms: np.ndarray  # cycle onsets of the run (of the last instance run, when there are several)
    spikes: list  # per target: (neurons, times) motor spikes of the whole run (times from t = 0)
    learned: np.ndarray  # (B,) bool
    target_onsets: list  # per target: the cycle onsets of its own instance's run (ms)

    def summary(self) -> dict:
        """The aggregate figures of the judged cycles (the tolerance is the one :func:`evaluate` judged with)."""
        flat = [e for row in self.errors for e in row]
        d = M.aggregate(flat)
        d["n_targets"] = len(self.errors)
        d["share_learned"] = float(np.mean(self.learned))
        d["judged_cycles"] = [int(c) for c in self.cycles]
        return d


def run_full(cpg_config: CPGConfig, weights, n_motor, t_sim: float, *, tonic: RateSchedule | None = None,
             x64: bool = False):
    """One continuous run of the full network with the pools of ``weights`` ``(G, n_pfn, >= max n_motor)``
    side by side. Returns (result, cpg, column offset of each pool)."""
    n_motor = np.asarray(n_motor, np.int64)
    cols = [np.asarray(weights[g][:, : n_motor[g]], np.float64) for g in range(len(n_motor))]
    Wcat = np.concatenate(cols, axis=1)
    cfg = cpg_config.replace(n_joints=1, neurons_per_joint=int(n_motor.sum()))
    cpg = build_cpg(cfg, motor_weights=Wcat)
    rec = phase_markers(cfg.n_phases) + ["motor"]  # every phase's bounds, and the pools
    sim = Simulator(cpg.net, cpg.inputs(t_sim, tonic=tonic), record_spikes=rec, x64=x64)
    res = sim.run(t_sim)
    return res, cpg, np.concatenate([[0], np.cumsum(n_motor)])


def evaluate(cpg_config: CPGConfig, targets: Targets, weights, *, cycles=range(1, 6), tonic_hz: float = 250.0,
             tonic: RateSchedule | None = None, x64: bool = False, tol_ms: float = 3.0, matching: str = "optimal",
             group_neurons: int = 2000, progress=None, instance_seeds=None) -> Evaluation:
    """Re-simulate the full network with the trained ``weights`` ``(B, n_pfn, >= max n_motor)`` and judge
    the cycles ``cycles`` of the continuous run (cycle 0 starts at the first H0 spike).

    ``instance_seeds``: None (every target on ``cpg_config``'s instance) or ``(B,)`` seeds: target b is judged
    on ``cpg_config.replace(seed=instance_seeds[b])``, the instance it was trained on; pools share a run only
    with pools of the same instance."""
    cycles = np.asarray(list(cycles), np.int64)
    if cycles.size == 0 or cycles.min() < 0:
        raise ValueError(f"cycles {cycles.tolist()} must be a non-empty list of cycle indices >= 0")
    W = np.asarray(weights)
    B = targets.n_targets
    if W.ndim != 3 or W.shape[0] != B or W.shape[2] < int(targets.n_motor.max()):
        raise ValueError(f"weights have shape {W.shape}; expected ({B}, n_pfn, >= {int(targets.n_motor.max())})")
    tonic = tonic or RateSchedule.constant(tonic_hz)
    t_sim = cpg_config.run_ms(cycles.max() + 2.5, min(tonic.rates), margin=1.1)
    seeds = check_instance_seeds(instance_seeds, B, cpg_config.seed)
    groups = []  # (seed, targets): pools of one instance side by side, up to group_neurons per run
    for sd in np.unique(seeds):
        cur, size = [], 0
        for b in np.flatnonzero(seeds == sd):
            n = int(targets.n_motor[b])
            if cur and size + n > group_neurons:
                groups.append((int(sd), cur))
                cur, size = [], 0
            cur.append(int(b))
            size += n
        groups.append((int(sd), cur))
    errors, spikes, onsets, t_on = [None] * B, [None] * B, None, [None] * B
    h = cpg_config.resolution
    for gi, (sd, g) in enumerate(groups):
        res, cpg, off = run_full(cpg_config.replace(seed=sd), W[g], targets.n_motor[g], t_sim, tonic=tonic, x64=x64)
        on = analysis.cycle_onsets(res, cpg)
        if on.size < cycles.max() + 2:
            raise RuntimeError(f"the run made {on.size - 1} complete cycles; cycles {cycles.tolist()} were asked for")
        onsets = on
        a, _ = cpg.net.populations["motor"]
        s, t = res.of("motor")
        st = stamps_of(t, h)
        on_st = stamps_of(on, h)
        for j, b in enumerate(g):
            m = (s >= a + off[j]) & (s < a + off[j + 1])
            nn, ss = s[m] - a - off[j], st[m]
            spikes[b] = (nn, t[m])
            t_on[b] = on
            desired = targets.of(b)
            row = []
            for c in cycles:
                k = (ss >= on_st[c]) & (ss < on_st[c + 1])
                rel = (ss[k] - on_st[c]) * h
                actual = [rel[nn[k] == i] for i in range(int(targets.n_motor[b]))]
                row.append(M.pool_errors(desired, actual, matching))
            errors[b] = row
        if progress is not None:
            progress(gi + 1, len(groups))
    learned = np.array([all(e.learned(tol_ms) for e in row) for row in errors])
    return Evaluation(errors, cycles, onsets, spikes, learned, t_on)
