"""The PFN's timing map across tonic rates: why a pattern learned at one rate does not hold at another.

For each network setting (``--levers``) and tonic rate (``--rates``), the upstream of the CPG (NPG, PFN and IN;
no motor pool) is simulated for ``--t-sim`` ms with a regular tonic drive, and every PFN neuron's first spike in
each cycle is read. Per rate:

* the NPG: period, chain-link length (onset of a chain neuron to the onset of the next), and the firing rate
  of the chain neurons (H and interneurons) while they are active;
* the PFN: the share of neurons that fire, and against the 250 Hz map (cycles ``--steady`` on, the cycles the
  trainer uses): how far each neuron's spike moves once time is normalised over the whole cycle (its spike
  time / the cycle length, times this rate's period: ms) and per phase (time from its phase's onset / that
  phase's length, times this rate's phase length), the neurons that fire at only one of the two rates, and the
  ratio of each neuron's latency (from the onset of the chain neuron that drives it) to the ratio of the links;
* the start-up: the same whole-cycle error of each of the first cycles against this rate's steady map.

The drive of every PFN neuron (its weight from its chain neuron, pA) is read from the network, to relate
latency to drive.

    python benchmarks/pfn_timing.py [--levers base,tonic_pfn_80,...] [--rates 150,...,600] [--tiny]
    python benchmarks/pfn_timing.py --calibrate 0,25,50,75,100,120,135,150   # a per-neuron tonic weight's bound

Writes benchmarks/results/pfn_timing.json (pfn_timing_calibration.json with --calibrate; neither with --tiny).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from common import report  # noqa: E402
from cpgjax import CPGConfig, build_cpg  # noqa: E402
from cpgjax.cpg import analysis
from cpgjax.sim.engine import Simulator  # noqa: E402
from cpgjax.sim.inputs import RateSchedule  # noqa: E402
from cpgjax.learn.upstream import upstream_config  # noqa: E402

#: the trainer's network (cpgjax.learn.presets.recommended) and the levers measured on it
BASE = dict(pfn_size=1000, w_drive=(200.0, 1100.0))
LEVERS = {
    "base": {},
    "tonic_pfn_50": {"w_tonic_pfn": 50.0},
    "tonic_pfn_80": {"w_tonic_pfn": 80.0},
    "tonic_pfn_100": {"w_tonic_pfn": 100.0},
    "default_cpg": "default",  # CPGConfig() itself
    "authors": "authors",  # CPGConfig.authors()
}
LATENCY_BINS = (0.0, 5.0, 10.0, 20.0, 40.0, 1e9)
BROKEN_MS = 20.0  # calibration: a median |whole-cycle error| above this means the PFN no longer follows its phase


def lever_config(name: str, tiny: bool) -> CPGConfig:
    spec = LEVERS[name]
    if spec == "default":
        cfg = CPGConfig()
    elif spec == "authors":
        cfg = CPGConfig.authors()
    else:
        cfg = CPGConfig(**BASE, **spec)
    if tiny:
        cfg = cfg.replace(phase_durations=(200.0, 200.0), pfn_size=100, pfn_indegree=50)
    return upstream_config(cfg)


class Map:
    """One run: per complete cycle ``c`` and PFN neuron ``n``, the first spike's time from the cycle onset
    (``t``, NaN: silent), from its phase's onset over that phase's length (``psi``), and from its chain neuron's
    onset (``lat``); the cycle onsets and lengths, the phase lengths ``(C, K)``, the chain links and rates."""

    def __init__(self, cfg: CPGConfig, rate: float, t_sim: float):
        cpg = build_cpg(cfg)
        res = Simulator(cpg.net, cpg.inputs(t_sim, tonic=RateSchedule.constant(rate)),
                        record_spikes=["npg", "pfn"]).run(t_sim)
        K, pops = cfg.n_phases, cpg.net.populations
        on = analysis.cycle_onsets(res, cpg)
        C = max(on.size - 1, 0)  # no rhythm (below ~175 Hz): no complete cycle
        a, b = pops["pfn"]
        N = b - a
        s, t = res.senders, res.times
        self.onsets, self.period = on, np.diff(on) if on.size > 1 else np.zeros(0)
        self.t = np.full((C, N), np.nan)
        self.psi = np.full((C, N), np.nan)
        self.lat = np.full((C, N), np.nan)
        self.phase_len = np.full((C, K), np.nan)
        links, rates = [], []
        ivs = analysis.phase_intervals(res, cpg)
        for c in range(C):
            t0, t1 = on[c], on[c + 1]
            for k in range(K):
                iv = ivs[k][(ivs[k][:, 0] >= t0) & (ivs[k][:, 0] < t1)]
                if not iv.size:
                    continue
                p0, p1 = iv[0]
                self.phase_len[c, k] = p1 - p0
                chain = np.arange(*pops[f"chain{k}"])
                ch_on = []
                for j, n in enumerate(chain):
                    ts = t[(s == n) & (t >= p0) & (t <= p1 + 1.0)]
                    ch_on.append(ts[0] if ts.size else np.nan)
                    if j < chain.size - 1 and ts.size > 2:
                        rates.append((ts.size - 1) / (ts[-1] - ts[0]) * 1000.0)
                ch_on = np.asarray(ch_on)
                links.extend(np.diff(ch_on).tolist())
                for j in range(chain.size - 1):
                    lo, hi = pops[f"pfn{k}.{j}"]
                    m = (s >= lo) & (s < hi) & (t >= t0) & (t < t1)
                    ss, tt = s[m] - a, t[m]
                    first = np.unique(ss, return_index=True)  # times are sorted: first index = first spike
                    n_idx, ft = first[0], tt[first[1]]
                    self.t[c, n_idx] = ft - t0
                    self.psi[c, n_idx] = (ft - p0) / (p1 - p0)
                    self.lat[c, n_idx] = ft - ch_on[j]
        self.links, self.chain_rates = np.asarray(links), np.asarray(rates)
        # drive weight of each PFN neuron from its chain neuron
        chain_all = np.concatenate([np.arange(*pops[f"chain{k}"]) for k in range(K)])
        m = np.isin(cpg.net.pre, chain_all) & (cpg.net.post >= a) & (cpg.net.post < b)
        self.drive = np.zeros(N)
        self.drive[cpg.net.post[m] - a] = cpg.net.weight[m]
        self.module = np.repeat(np.arange(K), cfg.pfn_size)

    def steady(self, first: int):
        """Per neuron: median over cycles ``first..`` of t / cycle, psi and latency; NaN where the neuron fired
        in under half of those cycles."""
        sl = slice(first, None)
        fired = np.isfinite(self.t[sl]).mean(0) >= 0.5
        with np.errstate(all="ignore"), warnings.catch_warnings():  # all-NaN columns: silent neurons
            warnings.simplefilter("ignore", RuntimeWarning)
            phi = np.nanmedian(self.t[sl] / self.period[sl, None], 0)
            psi = np.nanmedian(self.psi[sl], 0)
            lat = np.nanmedian(self.lat[sl], 0)
        return [np.where(fired, x, np.nan) for x in (phi, psi, lat)]


def _stats(d):
    d = d[np.isfinite(d)]
    if not d.size:
        return {"median_abs_ms": None, "p90_abs_ms": None, "mean_ms": None}
    return {"median_abs_ms": float(np.median(np.abs(d))), "p90_abs_ms": float(np.percentile(np.abs(d), 90)),
            "mean_ms": float(d.mean())}


def compare(ref: Map, run: Map, steady: int) -> dict:
    """``run``'s map against the reference (250 Hz) map, both from cycle ``steady`` on."""
    phi0, psi0, lat0 = ref.steady(steady)
    phi1, psi1, lat1 = run.steady(steady)
    P1 = float(np.median(run.period[steady:]))
    L1 = np.nanmedian(run.phase_len[steady:], 0)[ref.module]
    both = np.isfinite(phi0) & np.isfinite(phi1)
    link_ratio = float(np.median(run.links[np.isfinite(run.links)]) / np.median(ref.links[np.isfinite(ref.links)]))
    by_latency = []
    for lo, hi in zip(LATENCY_BINS[:-1], LATENCY_BINS[1:]):
        m = both & (lat0 >= lo) & (lat0 < hi)
        if m.sum() >= 5:
            by_latency.append({"latency_250_ms": [lo, min(hi, 1e3)], "n": int(m.sum()),
                               "latency_ratio": float(np.median(lat1[m] / lat0[m])),
                               "cycle_error_ms": float(np.median((phi1[m] - phi0[m]) * P1))})
    return {"period_ms": P1, "link_ms": float(np.nanmedian(run.links)), "link_ratio": link_ratio,
            "chain_rate_hz": float(np.median(run.chain_rates)) if run.chain_rates.size else None,
            "pfn_fire_share": float(np.isfinite(phi1).mean()),
            "share_fire_only_at_250": float((np.isfinite(phi0) & ~np.isfinite(phi1)).mean()),
            "share_fire_only_here": float((~np.isfinite(phi0) & np.isfinite(phi1)).mean()),
            "cycle_normalised": _stats((phi1 - phi0)[both] * P1),
            "phase_normalised": _stats((psi1 - psi0)[both] * L1[both]),
            "latency_ratio": float(np.median(lat1[both] / lat0[both])),
            "by_latency": by_latency}


def startup(run: Map, steady: int, n: int = 4) -> list:
    """Whole-cycle error of each of the first ``n`` cycles against the same rate's steady map."""
    phi, _, _ = run.steady(steady)
    P = float(np.median(run.period[steady:]))
    out = []
    for c in range(min(n, run.t.shape[0])):
        x = run.t[c] / run.period[c]
        both = np.isfinite(x) & np.isfinite(phi)
        out.append({"cycle": c + 1, "period_ms": float(run.period[c]), **_stats((x - phi)[both] * P),
                    "share_fire_changed": float((np.isfinite(x) != np.isfinite(phi)).mean())})
    return out


def drive_table(ref: Map, run: Map, steady: int, n_bins: int = 4) -> list:
    """Latency (250 Hz) and how it scales, by quartile of the drive weight."""
    phi0, _, lat0 = ref.steady(steady)
    _, _, lat1 = run.steady(steady)
    edges = np.quantile(ref.drive, np.linspace(0, 1, n_bins + 1))
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (ref.drive >= lo) & (ref.drive <= hi)
        ok = m & np.isfinite(lat0) & np.isfinite(lat1)
        out.append({"drive_pa": [float(lo), float(hi)], "silent_at_250": float((m & ~np.isfinite(phi0)).sum() / m.sum()),
                    "latency_250_ms": float(np.median(lat0[ok])) if ok.any() else None,
                    "latency_ratio": float(np.median(lat1[ok] / lat0[ok])) if ok.any() else None})
    return out


def calibrate(weights, t_sim: float, steady: int, tiny: bool, rate: float = 500.0) -> dict:
    """The bound of a per-neuron tonic weight onto the PFN. The trainer's network is run with one weight
    ``w_tonic_pfn`` for every PFN neuron, for each of ``weights``, at 250 Hz and at ``rate``; each neuron's
    whole-cycle error at ``rate`` (ms) is read per weight. Per weight: the error's median |e|, p90 |e| and mean,
    and the share of PFN neurons firing at both rates. Per neuron, the weight that zeroes its error (linear
    between the two grid weights around its sign change) or, without a sign change in the range, the grid weight
    of smallest |e|: the residual of that choice is what a per-neuron calibration could reach at best (each
    neuron's error read with every other neuron at the same grid weight; the PFN's own inhibition, -1 to -3 pA,
    couples them a little). A weight whose median |e| exceeds ``BROKEN_MS`` (the tonic alone then fires PFN
    neurons out of their phase) is reported and not chosen from."""
    E, per_w = [], {}
    for w in weights:
        cfg = upstream_config(CPGConfig(**BASE, w_tonic_pfn=float(w)))
        if tiny:
            cfg = cfg.replace(phase_durations=(200.0, 200.0), pfn_size=100, pfn_indegree=50)
        ref, run = Map(cfg, 250.0, t_sim), Map(cfg, rate, t_sim)
        phi0, _, _ = ref.steady(steady)
        phi1, _, _ = run.steady(steady)
        e = (phi1 - phi0) * float(np.median(run.period[steady:]))
        E.append(e)
        per_w[f"{w:g}"] = {**_stats(e), "pfn_fire_share_both": float(np.isfinite(e).mean())}
        print(f"calibrate: w_tonic_pfn {w:g}: median |e| {per_w[f'{w:g}']['median_abs_ms']}", file=sys.stderr,
              flush=True)
    # a weight at which the tonic alone fires PFN neurons out of their phase is no calibration: the map breaks
    # (median |e| of hundreds of ms); such weights are reported but not chosen from
    usable = [w for w in weights if (per_w[f"{w:g}"]["median_abs_ms"] or np.inf) < BROKEN_MS]
    keep = [i for i, w in enumerate(weights) if w in usable]
    E, wv = np.array(E)[keep], np.asarray(usable, float)
    best, resid, crossed = np.full(E.shape[1], np.nan), np.full(E.shape[1], np.nan), np.zeros(E.shape[1], bool)
    for i in range(E.shape[1]):
        ok = np.isfinite(E[:, i])
        if not ok.any():
            continue
        w_i, e_i = wv[ok], E[ok, i]
        j = int(np.argmin(np.abs(e_i)))
        best[i], resid[i] = w_i[j], e_i[j]
        for k in range(w_i.size - 1):
            if e_i[k] * e_i[k + 1] <= 0 and e_i[k] != e_i[k + 1]:
                best[i] = w_i[k] + (w_i[k + 1] - w_i[k]) * e_i[k] / (e_i[k] - e_i[k + 1])
                resid[i], crossed[i] = 0.0, True
                break
    fin = np.isfinite(best)
    rest = fin & ~crossed
    return {"rate_hz": rate, "weights_pa": [float(w) for w in weights], "weights_used_pa": [float(w) for w in usable],
            "per_weight": per_w,
            "per_neuron": {"share_with_zero_in_range": float(crossed[fin].mean()) if fin.any() else None,
                           "best_weight_quantiles_pa": {f"p{q}": float(np.percentile(best[fin], q))
                                                        for q in (5, 25, 50, 75, 95)} if fin.any() else None,
                           # the neurons no usable weight brings to zero: their smallest |e| on the grid
                           "share_without_zero": float(rest[fin].mean()) if fin.any() else None,
                           "residual_without_zero": _stats(resid[rest]),
                           # every firing neuron, a zeroed one counted as 0 (linear between grid weights: idealised)
                           "residual_all": _stats(resid)}}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--levers", default=",".join(LEVERS))
    ap.add_argument("--rates", default="150,200,250,300,400,500,600")
    ap.add_argument("--t-sim", type=float, default=9000.0)
    ap.add_argument("--steady", type=int, default=5, help="first cycle of the steady map (the trainer's skip_cycles)")
    ap.add_argument("--calibrate", default=None, help="instead: the per-neuron tonic weight's bound over these "
                    "weights onto the PFN (pA, comma list), 250 against 500 Hz; writes pfn_timing_calibration.json")
    ap.add_argument("--tiny", action="store_true")
    a = ap.parse_args(argv)
    if a.calibrate is not None:
        try:
            weights = [float(x) for x in a.calibrate.split(",")]
        except ValueError:
            ap.error(f"--calibrate: expected a comma list of weights (pA), got {a.calibrate!r}")
        if any(w < 0 for w in weights) or len(weights) < 2:
            ap.error("--calibrate: at least two weights, each >= 0 pA")
        t_sim, steady = (2500.0, 1) if a.tiny else (a.t_sim, a.steady)
        out = {"network": {"base": BASE}, "t_sim_ms": t_sim, "steady_from_cycle": steady,
               "calibration": calibrate(weights, t_sim, steady, a.tiny)}
        return report(out, os.path.join(os.path.dirname(os.path.abspath(__file__)), "results",
                                        "pfn_timing_calibration.json"), write=not a.tiny)
    rates = [float(x) for x in a.rates.split(",")]
    if 250.0 not in rates:
        ap.error("--rates must include 250 (the reference rate)")
    names = a.levers.split(",")
    for nm in names:
        if nm not in LEVERS:
            ap.error(f"--levers: unknown lever {nm!r}; known: {', '.join(LEVERS)}")
    if a.tiny:
        rates, a.t_sim, a.steady = [250.0, 500.0], 2500.0, 1
    out = {"network": {"base": BASE, "levers": {k: LEVERS[k] for k in names}}, "t_sim_ms": a.t_sim,
           "steady_from_cycle": a.steady, "levers": {}}
    for nm in names:
        cfg = lever_config(nm, a.tiny)
        t0 = time.perf_counter()
        maps = {r: Map(cfg, r, a.t_sim) for r in rates}
        ref = maps[250.0]
        row = {"rates": {}, "startup_250": startup(ref, a.steady)}
        for r in rates:
            if maps[r].period.size <= a.steady:
                row["rates"][f"{r:g}"] = {"period_ms": None, "note": "the NPG did not cycle"}
                continue
            row["rates"][f"{r:g}"] = compare(ref, maps[r], a.steady)
        if 500.0 in maps and maps[500.0].period.size > a.steady:
            row["drive_quartiles_500"] = drive_table(ref, maps[500.0], a.steady)
        out["levers"][nm] = row
        r5 = row["rates"].get("500", {})
        print(f"{nm}: 500 Hz cycle-normalised median |d| {r5.get('cycle_normalised', {}).get('median_abs_ms')} ms "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    return report(out, os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "pfn_timing.json"),
                  write=not a.tiny)


if __name__ == "__main__":
    main()
