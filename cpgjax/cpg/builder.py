"""The spiking CPG of Aljalbout et al.: neural phase generator (NPG), pattern forming networks (PFN) with
their inhibiting networks (IN), and the motor pool.

Every weight (pA) and delay (ms) is a field of :class:`CPGConfig`; defaults are the authors' values
(their public NEST code, summarised in docs/design.md, "The authors' implementation") except where noted.
Topology, per module k of ``n_phases`` (``n_k = duration_k // 35 - 1`` interneurons):

* NPG module: H, interneurons I_1..I_n ("intermediate T neurons" in the paper), a final T, and Q.
  H and each I_j: autapse ``w_autapse``; each excites Q_k (``w_chain_to_q``).
  Chain H -> I_1 -> ... -> I_n -> T: ``w_chain`` with delay ``d_chain``; each chain neuron inhibits its
  predecessor (``w_chain_back``). T_k inhibits Q_k, H_k and the I_k (``w_t_inhibit``), excites H_{k+1}
  (``w_t_next``) and inhibits IN_k (``w_t_to_in``). Q_k inhibits H, I and T of every other module
  (``w_q_inhibit``).
* Tonic drive: ``w_tonic`` onto every H, I and T (not Q); a regular spike train (the authors') or Poisson,
  with a :class:`~cpgjax.sim.inputs.RateSchedule`. A starter spike (``t_start``, ``w_start``) into H_0.
* PFN_k / IN_k: one-to-one PFN->IN ``w_pfn_to_in``, IN autapse ``w_in_autapse``, IN->PFN ``w_in_to_pfn``.
  PFN_k is split into ``n_k + 1`` sub-populations; sub-population j is driven all-to-all by chain neuron
  j (H, I_1, ..., I_n) with weights U(``w_drive``); inside each sub-population inhibition with fixed
  in-degree ``pfn_indegree`` (the authors' 800; autapses and multapses allowed) and weights U(``w_pfn_inhib``).
* Motor pool: all-to-all PFN -> motor, a fraction ``motor_inh_fraction`` of PFN neurons inhibitory with
  U(``w_motor_inh``), the rest U(``w_motor_exc``). These are the weights ReSuMe learns.

Default vs the authors' preset (:meth:`CPGConfig.authors`): the authors' code ran NEST-default PFN
neurons (the paper's random Table-1 parameters were never applied) with drive weights U(50, 1100) and a
PFN<->IN loop of +2000/-4000 pA; then only ~66% of PFN neurons fire (those driven below ~370 pA never do).
The default uses the paper's random PFN parameters, drive weights U(400, 1100) scaled per neuron by the
charge it needs to reach threshold (``drive_scaling="rheobase"``, see :func:`drive_scale`), the IN veto
scaled alike, and a +-8000 pA PFN<->IN loop: ~99% of PFN neurons then fire exactly once per cycle and none
more than once (measured figures in the README and pinned by tests/test_cpg.py).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..sim.inputs import MAX_JITTER, Inputs, RateSchedule
from ..sim.network import Network, NetworkBuilder, delay_to_steps
from ..sim.neuron import make_params
from ..util.values import is_finite, is_int, is_real

#: The paper's Table 1 ranges for PFN neurons (uniform), NEST names.
PFN_PARAM_RANGES: dict[str, tuple[float, float]] = {
    "I_e": (0.0, 150.0),
    "E_L": (-90.0, -70.0),
    "C_m": (100.0, 300.0),
    "tau_m": (9.0, 30.0),
    "V_th": (-50.0, -30.0),
    "V_reset": (-90.0, -60.0),
}


def motor_tonic_weights(gain: float, W):
    """The tonic input's weights onto the motor neurons, ``(M,)``: ``-gain`` times each neuron's summed PFN weights
    ``W`` ``(n_pfn, M)`` (NumPy or JAX); None when ``gain`` is 0 (no such input)."""
    return -gain * W.sum(axis=0) if gain else None


@dataclass(frozen=True)
class CPGConfig:
    """Everything that defines a CPG instance. Times in ms, weights in pA, rates in Hz."""

    phase_durations: tuple[float, ...] = (200.0, 300.0, 200.0, 300.0)  # authors' demo
    chain_link_ms: float = 35.0  # n_k = duration // chain_link_ms - 1 interneurons (authors)
    pfn_size: int = 500  # PFN (and IN) neurons per phase (authors: 500)
    n_joints: int = 8  # ALLBOT VR408: 8 servos
    neurons_per_joint: int = 25  # paper: 25 motor neurons per joint
    seed: int = 0
    pfn_params: str = "paper"  # "paper": random Table-1 parameters; "nest": NEST defaults (authors' code)
    resolution: float = 0.1
    # --- NPG (authors' values) ---
    w_autapse: float = 1100.0
    w_chain_to_q: float = 2000.0
    w_chain: float = 250.0
    d_chain: float = 20.0
    w_chain_back: float = -2500.0
    w_t_inhibit: float = -4000.0
    w_t_next: float = 20000.0
    w_t_to_in: float = -8000.0
    w_q_inhibit: float = -2000.0
    delay: float = 1.0  # every other delay (NEST default)
    # --- drive (authors' values) ---
    w_tonic: float = 100.0
    # The paper: "the external control inputs of the NPG are also propagated to this layer" (the PFN). The
    # authors' code did not; 0 keeps it off. > 0: the tonic generator also reaches every PFN neuron, with this
    # weight (pA) for a neuron of NEST-default rheobase (375 pA) and scaled per neuron by its own rheobase
    # current (:func:`tonic_scale`), so the tonic depolarises every PFN neuron by the same share of its
    # threshold gap as it does the NPG neurons. It makes PFN latencies shorten with the rate as the chain links
    # do (the chain neurons' own firing rate barely follows the tonic rate: benchmarks/pfn_timing.py).
    w_tonic_pfn: float = 0.0
    # The paper: the tonic input is "also propagated to the neurons in this pool" (the motor pool). > 0: the
    # tonic generator reaches motor neuron i with the weight -motor_tonic_gain * S_i, S_i the sum of its PFN
    # weights (pA). Each PFN neuron fires once per cycle, so i's mean PFN input is S_i e tau_syn / period; the
    # period's inverse is close to affine in the rate (1/P ~ a + b F over 200-600 Hz), and a gain of 1000 b
    # cancels the part of the mean input that grows with the rate. 0 (default): off, as the authors' code.
    # :func:`motor_tonic_gain_for` measures 1000 b for a network; benchmarks/motor_warp.py why it matters.
    motor_tonic_gain: float = 0.0
    tonic: RateSchedule = field(default_factory=lambda: RateSchedule.constant(250.0))
    tonic_kind: str = "regular"  # or "poisson"
    # A regular tonic train's interval jitter: each interval is the rate's period times 1 + U(-j, j), drawn from
    # the network's seed (:func:`tonic_seed`); 0 (the paper, the authors' code): a clock-regular train. The NPG's
    # transitions follow the train's spikes, so at a rate where a cycle locks to an odd number of periods the two
    # halves of every cycle fall differently on the train's grid; a small jitter spreads that over the cycles
    # (benchmarks/README.md, the walking robot across rates).
    tonic_jitter: float = 0.0
    tonic_stop: float = np.inf  # ms; the tonic input is cut from this time on
    t_start: float = 5.0
    w_start: float = 1800.0
    stop_time: float = np.inf  # ms; a stop input (strong inhibition of every NPG neuron) from this time
    w_stop: float = -20000.0
    # --- PFN / IN ---
    # authors: PFN->IN +2000 and IN->PFN -4000. That veto arrives ~3 ms after a PFN spike, too late for a
    # strongly driven PFN neuron when T's +20000 pA makes H burst at its refractory limit (2-3% then fire
    # twice per cycle). +-8000 makes the IN fire within ~0.5 ms: 100% of PFN neurons fire at most once.
    w_pfn_to_in: float = 8000.0
    w_in_autapse: float = 2000.0
    w_in_to_pfn: float = -8000.0
    w_drive: tuple[float, float] = (400.0, 1100.0)  # authors: U(50, 1100); below ~370 pA a neuron never fires
    drive_delay: tuple[float, float] | None = None  # None: `delay`; (lo, hi) ms: each chain -> PFN drive synapse
    # gets a delay drawn uniformly from the grid steps in [lo, hi] (spreads the PFN's volleys, which otherwise
    # come locked to the chain neurons' spikes, over the cycle)
    drive_scaling: str = "rheobase"  # "none" (authors) or "rheobase": scale by (V_th-E_L)/15 * C_m/250
    pfn_indegree: int = 800
    w_pfn_inhib: tuple[float, float] = (-3.0, -1.0)
    # --- motor pool ---
    motor_inh_fraction: float = 0.2
    w_motor_inh: tuple[float, float] = (-25.0, -1.0)  # paper: U(-25, -1); the authors' code U(-50, -1)
    w_motor_exc: tuple[float, float] = (1.0, 5.0)
    # --- symmetry ---
    # False (the paper, the authors' code): every phase's PFN and IN are drawn apart. True: a CPG of 2h phases
    # whose phase k + h lasts as long as phase k plays phase k's PFN again: the same Table-1 parameters, drive
    # weights and delays, lateral inhibition and motor signs, neuron for neuron (:func:`mirror_pfn`). A gait
    # whose second half repeats the first on the other side (a walk's two diagonal pairs) is then played by the
    # same neurons' timing on both sides, so whatever timing error one side gets the other gets half a cycle on.
    mirror_halves: bool = False

    def __post_init__(self):
        _check_config(self)

    @property
    def n_phases(self) -> int:
        return len(self.phase_durations)

    @property
    def n_motor(self) -> int:
        return self.n_joints * self.neurons_per_joint

    def motor_tonic_weights(self, W):
        """The tonic input's weights onto the motor neurons, ``(M,)`` (:func:`motor_tonic_weights` with this
        config's ``motor_tonic_gain``); None when the gain is 0 (no such input)."""
        return motor_tonic_weights(self.motor_tonic_gain, W)

    def run_ms(self, cycles: float, tonic_hz: float = 250.0, *, margin: float = 1.3) -> float:
        """Simulated time (ms, on the grid) long enough for ``cycles`` CPG cycles at tonic ``tonic_hz``: the
        configured period, stretched by ``250 / tonic_hz`` below 250 Hz (the rhythm slows there; above it the
        250 Hz period bounds it), times ``margin`` for the start-up and the period's spread."""
        period = sum(self.phase_durations) * max(1.0, 250.0 / tonic_hz)
        return round(cycles * period * margin / self.resolution) * self.resolution

    def n_interneurons(self, k: int) -> int:
        return max(int(self.phase_durations[k] // self.chain_link_ms) - 1, 1)

    def replace(self, **kw) -> "CPGConfig":
        return dataclasses.replace(self, **kw)

    @classmethod
    def authors(cls, **kw) -> "CPGConfig":
        """The authors' NEST code as it actually ran: NEST-default PFN neurons, U(50, 1100) drive,
        U(-50, -1) inhibitory motor weights, a 24-neuron motor pool."""
        base = dict(pfn_params="nest", drive_scaling="none", w_drive=(50.0, 1100.0), w_pfn_to_in=2000.0,
                    w_in_to_pfn=-4000.0, w_motor_inh=(-50.0, -1.0), n_joints=1, neurons_per_joint=24)
        base.update(kw)
        return cls(**base)

    @classmethod
    def self_sustaining(cls, **kw) -> "CPGConfig":
        """The paper's claim that the NPG keeps oscillating without the tonic input: the chain weight raised from
        the authors' 250 to 380 pA (docs/design.md). With the drive on, the period is shorter than the
        default's (788 ms at 250 Hz against 1000); after the tonic input is cut (``tonic_stop``) the rhythm runs
        on at its own period (1034 ms, whatever the rate before) until the stop input (``stop_time``) ends it
        (measured and pinned in tests/test_cpg.py; the curve in benchmarks/README.md)."""
        base = dict(w_chain=380.0)
        base.update(kw)
        return cls(**base)

    @classmethod
    def npg_only(cls, **kw) -> "CPGConfig":
        """Only the rhythm generator (no PFN, IN or motor pool): fast to simulate."""
        base = dict(pfn_size=0, n_joints=0)
        base.update(kw)
        return cls(**base)


MAX_WEIGHT_PA = 1e7  # no weight of the CPG comes near it (the largest is 20000 pA); float32 sums stay finite
_INT_FIELDS = ("pfn_size", "n_joints", "neurons_per_joint", "seed", "pfn_indegree")
_WEIGHT_FIELDS = ("w_autapse", "w_chain_to_q", "w_chain", "w_chain_back", "w_t_inhibit", "w_t_next", "w_t_to_in",
                  "w_q_inhibit", "w_tonic", "w_tonic_pfn", "w_start", "w_stop", "w_pfn_to_in", "w_in_autapse",
                  "w_in_to_pfn")


def _check_config(c: "CPGConfig") -> None:
    """Every field's type and range, before anything is built (a wrong value names the field, its value and
    what is expected)."""
    def bad(name, expected):
        raise ValueError(f"CPGConfig.{name} = {getattr(c, name)!r}: expected {expected}")

    for name in _INT_FIELDS:
        v = getattr(c, name)
        if not is_int(v) or v < 0:
            bad(name, "an integer >= 0")
    if c.seed >= 2**63:
        bad("seed", "an integer in [0, 2**63)")
    for name in _WEIGHT_FIELDS:
        v = getattr(c, name)
        if not (is_finite(v) and abs(v) <= MAX_WEIGHT_PA):
            bad(name, f"a finite weight in pA, |w| <= {MAX_WEIGHT_PA:g}")
    r = c.resolution
    if not (is_finite(r) and 0.001 <= r <= 10):
        bad("resolution", "a step in [0.001, 10] ms")
    for name in ("delay", "d_chain"):
        v = getattr(c, name)
        if not (is_finite(v) and v <= 1000):
            bad(name, "a finite delay in ms, <= 1000")
        delay_to_steps([v], r, where=f"CPGConfig.{name}")  # on the grid, >= one step
    cl = c.chain_link_ms
    if not (is_finite(cl) and cl > 0):
        bad("chain_link_ms", "a finite time > 0 ms (each phase has duration // chain_link_ms - 1 interneurons)")
    if not isinstance(c.phase_durations, (tuple, list)) or not all(is_real(x) for x in c.phase_durations):
        bad("phase_durations", "a tuple of at least 2 durations in ms")
    d = np.asarray(c.phase_durations, np.float64)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"CPGConfig.phase_durations {c.phase_durations}: at least 2 phases are needed")
    if (~np.isfinite(d)).any() or (d < 2 * cl).any():
        raise ValueError(f"CPGConfig.phase_durations {c.phase_durations}: each must be >= "
                         f"{2 * cl} ms (two chain links of chain_link_ms = {cl})")
    if c.pfn_params not in ("paper", "nest"):
        raise ValueError(f"CPGConfig.pfn_params = {c.pfn_params!r}; expected 'paper' or 'nest'")
    if c.tonic_kind not in ("regular", "poisson"):
        raise ValueError(f"CPGConfig.tonic_kind = {c.tonic_kind!r}; expected 'regular' or 'poisson'")
    j = c.tonic_jitter
    if not (is_finite(j) and 0 <= j <= MAX_JITTER):
        bad("tonic_jitter", f"a share of the tonic period in [0, {MAX_JITTER}] (0: a clock-regular train)")
    if j > 0 and c.tonic_kind != "regular":
        bad("tonic_jitter", "0 with a Poisson tonic drive (a Poisson train has no period to jitter)")
    if not isinstance(c.tonic, RateSchedule):
        bad("tonic", "a cpgjax.RateSchedule (for a constant rate: RateSchedule.constant(250.0))")
    for name in ("tonic_stop", "stop_time"):
        v = getattr(c, name)
        if not (is_real(v) and not math.isnan(v) and v >= 0):
            bad(name, "a time >= 0 ms (inf: never)")
    ts = c.t_start
    if not (is_finite(ts) and ts >= r):
        bad("t_start", f"a finite time >= one step ({r} ms): the starter spike must lie inside the run")
    for name in ("w_drive", "w_pfn_inhib", "w_motor_inh", "w_motor_exc"):
        v = getattr(c, name)
        if not (isinstance(v, (tuple, list)) and len(v) == 2 and all(is_finite(x) and abs(x) <= MAX_WEIGHT_PA for x in v)
                and v[0] <= v[1]):
            bad(name, "(lo, hi) finite weights in pA with lo <= hi")
    if c.w_pfn_inhib[1] > 0 or c.w_motor_inh[1] > 0:
        bad("w_pfn_inhib" if c.w_pfn_inhib[1] > 0 else "w_motor_inh", "inhibitory weights (lo <= hi <= 0 pA)")
    if c.w_motor_exc[0] < 0:
        bad("w_motor_exc", "excitatory weights (0 <= lo <= hi pA)")
    if c.drive_delay is not None:
        dd = c.drive_delay
        if not (isinstance(dd, (tuple, list)) and len(dd) == 2 and all(is_real(x) for x in dd)):
            raise ValueError(f"CPGConfig.drive_delay = {dd!r}; expected None or (lo, hi) ms")
        lo, hi = delay_to_steps(dd, r, where="CPGConfig.drive_delay")  # finite, on the grid, >= 1 step
        if not lo <= hi <= round(100.0 / r):
            raise ValueError(f"CPGConfig.drive_delay = {dd!r}; expected lo <= hi <= 100 ms")
    if c.drive_scaling not in ("none", "rheobase"):
        raise ValueError(f"CPGConfig.drive_scaling = {c.drive_scaling!r}; expected 'none' or 'rheobase'")
    g = c.motor_tonic_gain
    if not (is_finite(g) and 0 <= g <= 1):
        bad("motor_tonic_gain", "a gain in [0, 1] (pA of tonic weight per pA of a motor neuron's summed PFN weights)")
    if g > 0 and c.tonic_kind != "regular":
        bad("motor_tonic_gain", "0 with a Poisson tonic drive (the motor layer carries a regular drive's spikes)")
    if c.w_tonic_pfn < 0:
        bad("w_tonic_pfn", "an excitatory weight >= 0 pA (0: the tonic input does not reach the PFN)")
    if not isinstance(c.mirror_halves, (bool, np.bool_)):
        bad("mirror_halves", "True or False")
    if c.mirror_halves:
        K = len(c.phase_durations)
        if K % 2 or any(c.phase_durations[k] != c.phase_durations[k + K // 2] for k in range(K // 2)):
            bad("mirror_halves", f"False for phases {tuple(c.phase_durations)}: True needs an even number of phases, "
                "phase k + K/2 as long as phase k")
    m = c.motor_inh_fraction
    if not (is_real(m) and 0 <= m <= 1):
        raise ValueError(f"CPGConfig.motor_inh_fraction = {m} must be in [0, 1]")


def check_instance_seeds(seeds, n: int, default: int) -> np.ndarray:
    """``(n,)`` int64 network seeds, one per target: ``default`` (a ``CPGConfig.seed``) for every target when
    ``seeds`` is None; else ``seeds``, checked (``n`` integers >= 0). Target b's network is
    ``cfg.replace(seed=seeds[b])``."""
    if seeds is None:
        return np.full(n, default, np.int64)
    a = np.asarray(seeds)
    if a.ndim != 1 or a.size != n or (a.size and not np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"instance_seeds: expected {n} integers (one network seed per target), got shape "
                         f"{a.shape} of {a.dtype}")
    if (a < 0).any():
        raise ValueError(f"instance_seeds[{int(np.argmax(a < 0))}] = {int(a[a < 0][0])}: seeds must be >= 0")
    return a.astype(np.int64)


@dataclass
class CPG:
    """A built CPG: the network, its inputs for a given run length, and named index ranges.

    ``net.populations`` holds, per module k: ``H{k}``, ``I{k}`` (interneurons), ``T{k}``, ``Q{k}``,
    ``npg{k}`` (all four), ``chain{k}`` (H, I..., T in chain order), ``pfn{k}``, ``pfn{k}.{j}`` (sub-
    population driven by chain neuron j), ``in{k}``; and ``npg``, ``pfn``, ``in``, ``motor``, ``joint{j}``.
    ``pfn_inhibitory``: bool ``(n_pfn_total,)`` which PFN neurons project inhibitory onto the motor pool.
    ``motor_pre``: global indices ``(n_pfn_total,)`` of the PFN neurons in the order of the motor weight
    matrix rows (row r of ``motor_weights`` is the synapse row of neuron ``motor_pre[r]``).
    """

    config: CPGConfig
    net: Network
    pfn_inhibitory: np.ndarray
    motor_weights: np.ndarray  # (n_pfn_total, n_motor) the initial PFN->motor weights (also inside net)
    motor_pre: np.ndarray = None  # (n_pfn_total,) int64 global PFN indices of the weight rows
    motor_rng_state: dict = None  # the builder's generator state just before it drew the motor weights

    def initial_motor_weights(self, n_motor: int) -> np.ndarray:
        """The random initial PFN->motor weights ``(n_pfn_total, n_motor)`` that ``build_cpg`` gives this
        network with a motor pool of ``n_motor`` neurons (the motor weights are its last draw)."""
        rng = np.random.default_rng()
        rng.bit_generator.state = self.motor_rng_state
        return _draw_motor_weights(rng, self.config, self.pfn_inhibitory, int(n_motor))

    def indices(self, name: str) -> np.ndarray:
        return self.net.indices(name)

    def inputs(self, t_sim: float, *, tonic: RateSchedule | None = None) -> Inputs:
        """Tonic drive, starter spike and optional stop input for a run of ``t_sim`` ms. A Poisson drive is
        drawn by the simulator from the key it is given (``Simulator(..., key=)``), not here."""
        cfg = self.config
        h = cfg.resolution
        sched = tonic or cfg.tonic
        inp = Inputs()
        driven = np.concatenate([self.indices(f"chain{k}") for k in range(cfg.n_phases)])
        w = np.full(driven.size, cfg.w_tonic)
        if cfg.w_tonic_pfn > 0 and cfg.pfn_size:  # one generator for both, so a live source drives both
            pfn = self.indices("pfn")
            p = self.net.params
            scale = tonic_scale(p.V_th[pfn] - p.E_L[pfn], p.C_m[pfn], p.tau_m[pfn], p.I_e[pfn])
            driven, w = np.concatenate([driven, pfn]), np.concatenate([w, cfg.w_tonic_pfn * scale])
        if cfg.motor_tonic_gain > 0 and cfg.n_motor and cfg.pfn_size:
            driven = np.concatenate([driven, self.indices("motor")])
            w = np.concatenate([w, cfg.motor_tonic_weights(self.motor_weights)])
        if np.isfinite(cfg.tonic_stop):
            ts, rs = list(sched.times), list(sched.rates)
            keep = [i for i, t in enumerate(ts) if t < cfg.tonic_stop]
            sched = RateSchedule(tuple(ts[i] for i in keep) + (float(cfg.tonic_stop),),
                                 tuple(rs[i] for i in keep) + (0.0,))
        if cfg.tonic_kind == "regular":
            inp.add_regular(sched, t_sim, driven, w, cfg.delay, h, jitter=cfg.tonic_jitter, seed=tonic_seed(cfg))
        else:
            inp.add_poisson(sched, driven, w, cfg.delay, h)
        inp.add_spike_generator([cfg.t_start], self.indices("H0"), cfg.w_start, cfg.delay, h)
        if np.isfinite(cfg.stop_time) and cfg.stop_time < t_sim:
            h_ = cfg.resolution
            times = np.arange(np.ceil(cfg.stop_time / h_), round(t_sim / h_), round(2.0 / h_)) * h_
            inp.add_spike_generator(times, self.indices("npg"), cfg.w_stop, cfg.delay, h)
        return inp


def drive_scale(gap_mv, c_m, tau_m, i_e):
    """Factor on a PFN neuron's drive weights relative to a NEST-default neuron (15 mV gap, 250 pF,
    10 ms, no bias): the charge needed to reach threshold, less what the bias current provides."""
    need = gap_mv - i_e * tau_m / c_m  # mV still missing at rest after the bias current
    ref = 15.0
    return np.clip(need / ref, 0.05, None) * (c_m / 250.0)


def tonic_scale(gap_mv, c_m, tau_m, i_e):
    """Factor on a PFN neuron's tonic weight relative to a NEST-default neuron: its rheobase current (the steady
    current that brings it to threshold, less its bias) over the default neuron's 375 pA (15 mV * 250 pF / 10 ms).
    A steady input of the same share of the rheobase depolarises every neuron by the same share of its gap."""
    return drive_scale(gap_mv, c_m, tau_m, i_e) * (10.0 / np.asarray(tau_m))


def _pfn_params(cfg: CPGConfig, n: int, rng: np.random.Generator):
    if cfg.pfn_params == "nest" or n == 0:
        return make_params(n)
    draw = {k: rng.uniform(lo, hi, n) for k, (lo, hi) in PFN_PARAM_RANGES.items()}
    # Table 1 allows V_reset above V_th's lower range only below threshold: NEST requires V_reset < V_th.
    draw["V_reset"] = np.minimum(draw["V_reset"], draw["V_th"] - 1.0)
    draw["V_m"] = draw["E_L"].copy()
    return make_params(n, **draw)


def tonic_seed(cfg: CPGConfig) -> list:
    """The seed a jittered tonic train (``tonic_jitter``) is drawn from: the network's, apart from the builder's."""
    return [int(cfg.seed), 0x7041C]


def mirror_pfn(cfg: CPGConfig) -> np.ndarray:
    """``(n_pfn_total,)`` the PFN neuron (index into the PFN, phase-major) that plays neuron ``i``'s part half a
    cycle on: ``i`` shifted by ``K/2`` phases (an involution). With ``cfg.mirror_halves`` the two are the same draw."""
    K, n = cfg.n_phases, cfg.pfn_size
    if K % 2:
        raise ValueError(f"mirror_pfn: {K} phases; a half-cycle shift needs an even number")
    return (np.arange(K * n) + (K // 2) * n) % (K * n)


def _draw_motor_weights(rng, cfg: CPGConfig, inh: np.ndarray, n_motor: int) -> np.ndarray:
    n_pfn = inh.size
    return np.where(inh[:, None], rng.uniform(*cfg.w_motor_inh, (n_pfn, n_motor)),
                    rng.uniform(*cfg.w_motor_exc, (n_pfn, n_motor)))


def _add_neurons(b: NetworkBuilder, cfg: CPGConfig, rng):
    """Every population, in the network's order: per phase H, I, T, Q; the PFN per phase (its Table-1
    parameters drawn here, before any connection); the IN per phase; the motor pool."""
    K = cfg.n_phases
    mods = []
    for k in range(K):
        H = b.add(f"H{k}", make_params(1))
        I = b.add(f"I{k}", make_params(cfg.n_interneurons(k)))
        T = b.add(f"T{k}", make_params(1))
        Q = b.add(f"Q{k}", make_params(1))
        mods.append((H, I, T, Q))
    drawn = K // 2 if cfg.mirror_halves else K
    pfn_params = [_pfn_params(cfg, cfg.pfn_size, rng) for _ in range(drawn)]
    pfn_params += pfn_params[: K - drawn]  # mirror_halves: phase k + K/2 takes phase k's draw
    pfns = [b.add(f"pfn{k}", pfn_params[k]) for k in range(K)]
    ins = [b.add(f"in{k}", make_params(cfg.pfn_size)) for k in range(K)]
    return mods, pfn_params, pfns, ins, b.add("motor", make_params(cfg.n_motor))


def _connect_phase(b: NetworkBuilder, cfg: CPGConfig, mods, k: int) -> np.ndarray:
    """Phase ``k``'s NPG module: the chain H -> I... -> T, the persistent neurons' autapses, Q and the
    inhibition of the other phases, T's hand-over to the next phase. Returns the persistent neurons (H, I)."""
    H, I, T, Q = mods[k]
    d, dc = cfg.delay, cfg.d_chain
    chain = np.concatenate([H, I, T])
    persistent = np.concatenate([H, I])
    b.populations[f"chain{k}"] = (int(H[0]), int(T[0]) + 1)
    b.populations[f"npg{k}"] = (int(H[0]), int(Q[0]) + 1)
    b.connect(persistent, persistent, cfg.w_autapse, d)
    b.connect(persistent, Q, cfg.w_chain_to_q, d)
    b.connect(chain[:-1], chain[1:], cfg.w_chain, dc)
    b.connect(chain[1:], chain[:-1], cfg.w_chain_back, d)
    b.connect(T, np.concatenate([Q, persistent]), cfg.w_t_inhibit, d)
    b.connect(T, mods[(k + 1) % len(mods)][0], cfg.w_t_next, d)
    others = np.concatenate([np.concatenate([m[0], m[1], m[2]]) for j, m in enumerate(mods) if j != k])
    b.connect(Q, others, cfg.w_q_inhibit, d)
    return persistent


def _connect_pfn(b: NetworkBuilder, cfg: CPGConfig, rng, k: int, P, IN, T, persistent, pp) -> None:
    """Phase ``k``'s pattern forming network ``P`` (parameters ``pp``) and its inhibiting network ``IN``: the IN's
    veto, T's reset of the IN, one sub-population per persistent chain neuron driven by it (drive weights
    and delays drawn here), and the PFN's sparse lateral inhibition."""
    d = cfg.delay
    b.connect(P, IN, cfg.w_pfn_to_in, d)
    b.connect(IN, IN, cfg.w_in_autapse, d)
    w_in_pfn = np.full(P.size, cfg.w_in_to_pfn)
    if cfg.drive_scaling == "rheobase":  # keep the IN's veto in proportion to the drive it must stop
        w_in_pfn = w_in_pfn * np.maximum(1.0, drive_scale(pp.V_th - pp.E_L, pp.C_m, pp.tau_m, pp.I_e))
    b.connect(IN, P, w_in_pfn, d)
    b.connect(T, IN, cfg.w_t_to_in, d)
    for j, (drv, sub) in enumerate(zip(persistent, np.array_split(P, persistent.size))):
        a0 = int(sub[0])
        b.populations[f"pfn{k}.{j}"] = (a0, a0 + sub.size)
        w = rng.uniform(*cfg.w_drive, sub.size)
        if cfg.drive_scaling == "rheobase":
            local = sub - int(P[0])
            w = w * drive_scale(pp.V_th[local] - pp.E_L[local], pp.C_m[local], pp.tau_m[local], pp.I_e[local])
        dd = d
        if cfg.drive_delay is not None:
            lo, hi = delay_to_steps(cfg.drive_delay, cfg.resolution, where="CPGConfig.drive_delay")
            dd = rng.integers(lo, hi + 1, sub.size) * cfg.resolution
        b.connect(np.full(sub.size, drv), sub, w, dd)
        pre = rng.integers(0, sub.size, (sub.size, cfg.pfn_indegree))
        wi = rng.uniform(*cfg.w_pfn_inhib, (sub.size, cfg.pfn_indegree))
        b.connect(sub[pre], np.repeat(sub, cfg.pfn_indegree).reshape(sub.size, -1), wi, d)


def _name_populations(b: NetworkBuilder, cfg: CPGConfig, mods, pfns, ins, motor) -> None:
    b.populations["npg"] = (int(mods[0][0][0]), int(mods[-1][3][0]) + 1)
    if cfg.pfn_size:
        b.populations["pfn"] = (int(pfns[0][0]), int(pfns[-1][-1]) + 1)
        b.populations["in"] = (int(ins[0][0]), int(ins[-1][-1]) + 1)
    b.populations["motor"] = (int(motor[0]), int(motor[0]) + motor.size) if motor.size else (b._n, b._n)
    for j in range(cfg.n_joints):
        a0 = int(motor[0]) + j * cfg.neurons_per_joint if motor.size else b._n
        b.populations[f"joint{j}"] = (a0, a0 + cfg.neurons_per_joint)


def _motor_layer(cfg: CPGConfig, rng, n_pfn: int, motor_weights):
    """Which PFN neurons inhibit the motor pool, the RNG state the initial weights are drawn from, and the
    weights ``(n_pfn, n_motor)``: drawn, or ``motor_weights`` (checked) in their place."""
    inh = np.zeros(n_pfn, bool)
    if cfg.mirror_halves and n_pfn:  # the second half's signs are the first half's
        h = n_pfn // 2
        inh[rng.permutation(h)[: int(round(cfg.motor_inh_fraction * h))]] = True
        inh[h:] = inh[:h]
    else:
        inh[rng.permutation(n_pfn)[: int(round(cfg.motor_inh_fraction * n_pfn))]] = True
    motor_state = rng.bit_generator.state
    W = _draw_motor_weights(rng, cfg, inh, cfg.n_motor)
    if motor_weights is not None:
        mw = np.asarray(motor_weights, np.float64)
        if mw.shape != W.shape:
            raise ValueError(f"motor_weights has shape {mw.shape}; this CPG needs (n_pfn, n_motor) = {W.shape}")
        if (~np.isfinite(mw)).any():
            raise ValueError("motor_weights must be finite")
        W = mw
    return inh, motor_state, W


def build_cpg(cfg: CPGConfig = CPGConfig(), motor_weights=None) -> CPG:
    """Build the CPG network of ``cfg`` (deterministic in ``cfg.seed``).

    ``motor_weights``: PFN->motor weights ``(n_pfn_total, n_motor)`` (pA) to use instead of the random
    initial ones (trained or constructed weights); every other part of the network is unchanged.

    The steps (one RNG, drawn in this order): the neurons, then per phase its NPG module and its PFN + IN,
    the population names, the motor layer.
    """
    rng = np.random.default_rng(cfg.seed)
    b = NetworkBuilder(cfg.resolution)
    mods, pfn_params, pfns, ins, motor = _add_neurons(b, cfg, rng)
    K, states = cfg.n_phases, []
    for k in range(K):
        persistent = _connect_phase(b, cfg, mods, k)
        if cfg.pfn_size:
            r = rng
            if cfg.mirror_halves and k >= K // 2:  # phase k - K/2's draws again, from its generator state
                r = np.random.default_rng()
                r.bit_generator.state = states[k - K // 2]
            else:
                states.append(rng.bit_generator.state)
            _connect_pfn(b, cfg, r, k, pfns[k], ins[k], mods[k][2], persistent, pfn_params[k])
    _name_populations(b, cfg, mods, pfns, ins, motor)
    all_pfn = np.concatenate(pfns) if pfns else np.zeros(0, np.int64)
    inh, motor_state, W = _motor_layer(cfg, rng, all_pfn.size, motor_weights)
    if all_pfn.size and cfg.n_motor:
        b.all_to_all(all_pfn, motor, W, cfg.delay)
    return CPG(cfg, b.build(), inh, W, all_pfn.astype(np.int64), motor_state)
