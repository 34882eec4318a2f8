"""Angle sources for the serial driver: each ``next(dt)`` returns the servo commands ``(8,)`` (degrees,
library order) for the next control tick of ``dt`` seconds, and ``speed_up(factor)`` changes its speed live.

* :class:`GaitSource`: a gait of :mod:`cpgjax.robot.gaits`, its phase integrated tick by tick (a period
  change mid-cycle is continuous).
* :class:`TrajectorySource`: a recorded trajectory file (``.npz`` with ``commands`` ``(T, 8)`` and
  ``control_dt``, or ``.csv`` with ``t_s`` and 8 servo columns), played at a speed factor, looped or once.
* :class:`CPGSource`: a CPG simulated live with the engine (:class:`cpgjax.Simulator`, one chunk per tick)
  and its motor spikes decoded with the shared population code (:class:`cpgjax.PopulationCode`); the tonic
  drive rate (which sets the CPG's speed) can change at any tick.
"""
from __future__ import annotations

import collections
import dataclasses
import pathlib
import threading
import time

import jax
import numpy as np

from ..learn import readout as _readout
from .. import CPGConfig, PopulationCode, Simulator, build_cpg
from ..sim.inputs import RateSchedule, RegularDrive
from ..util.values import is_finite
from ..robot import allbot, gaits


def _check_commands(c: np.ndarray, where: str) -> np.ndarray:
    if c.ndim != 2 or c.shape[1] != allbot.N_SERVOS or c.shape[0] < 1:
        raise ValueError(f"{where}: servo commands must have shape (T >= 1, {allbot.N_SERVOS}) in library order, "
                         f"got {c.shape}")
    lo, hi = allbot.SERVO_RANGE_DEG
    bad = ~np.isfinite(c) | (c < lo) | (c > hi)
    if bad.any():
        r, j = np.argwhere(bad)[0]
        raise ValueError(f"{where}: row {r}, servo {j} ({allbot.SERVO_NAMES[j]}) = {c[r, j]} is not an angle "
                         f"in [{lo:g}, {hi:g}] degrees")
    return c


class GaitSource:
    def __init__(self, kind: str = "walk", period_s: float = 1.6):
        if not isinstance(kind, str) or kind not in gaits.GAITS:
            raise ValueError(f"GaitSource: kind = {kind!r} is not a gait; known: {list(gaits.GAITS)}")
        self.kind, self.phase = kind, 0.0
        self.set_period(period_s)

    def set_period(self, period_s: float):
        if not (is_finite(period_s) and 0.2 <= period_s <= 60.0):
            raise ValueError(f"GaitSource: period_s = {period_s!r} (the gait period): expected 0.2 .. 60 s")
        self.period_s = float(period_s)

    def speed_up(self, factor: float):
        self.set_period(self.period_s / factor)

    def describe(self) -> str:
        return f"gait {self.kind}, period {self.period_s:.3f} s"

    def next(self, dt: float) -> np.ndarray:
        a = gaits.commands_at_phase(self.phase, self.kind)[0]
        self.phase = (self.phase + dt / self.period_s) % 1.0
        return a


class TrajectorySource:
    def __init__(self, path, *, loop: bool = True, speed: float = 1.0):
        self.path = pathlib.Path(path)
        self.commands, self.control_dt = load_trajectory(self.path)
        self.loop, self.speed, self.t = loop, float(speed), 0.0

    @property
    def duration_s(self) -> float:
        return len(self.commands) * self.control_dt

    def speed_up(self, factor: float):
        s = self.speed * factor
        if not 0.05 <= s <= 20:
            raise ValueError(f"playback speed {s}: expected 0.05 .. 20")
        self.speed = s

    def describe(self) -> str:
        return f"trajectory {self.path.name}, speed x{self.speed:.2f}"

    def next(self, dt: float) -> np.ndarray:
        n = len(self.commands)
        x = round(self.t / self.control_dt, 9)  # ticks land on the file's rows despite float sums
        if not self.loop and x > n - 1:
            raise StopIteration
        i = int(np.floor(x))
        f = x - i
        a = self.commands[i % n] * (1 - f) + self.commands[(i + 1) % n if self.loop else min(i + 1, n - 1)] * f
        self.t += dt * self.speed
        if self.loop:
            self.t %= self.duration_s
        return a


def load_trajectory(path) -> tuple[np.ndarray, float]:
    """``(commands (T, 8) degrees, control_dt s)`` of a ``.npz`` or ``.csv`` trajectory, validated."""
    path = pathlib.Path(path)
    if not path.exists():
        raise ValueError(f"trajectory file {path} does not exist")
    if path.stat().st_size == 0:
        raise ValueError(f"trajectory file {path} is empty (0 bytes)")
    if path.suffix == ".npz":
        import zipfile

        if not zipfile.is_zipfile(path):
            raise ValueError(f"trajectory file {path}: not an .npz archive (expected commands (T, 8) in degrees and "
                             "control_dt in seconds)")
        with np.load(path, allow_pickle=False) as z:
            if "commands" not in z:
                raise ValueError(f"{path}: no 'commands' array (expected commands (T, 8) in degrees and "
                                 f"control_dt in seconds); found {list(z.keys())}")
            c = np.asarray(z["commands"], np.float64)
            dt = float(z["control_dt"]) if "control_dt" in z else allbot.CONTROL_DT_S
    elif path.suffix == ".csv":
        rows = np.genfromtxt(path, delimiter=",", names=True, dtype=np.float64)
        names = rows.dtype.names or ()
        if "t_s" not in names or len(names) != 9:
            raise ValueError(f"{path}: expected a header 't_s' and 8 servo columns (library order), got {names}")
        t = np.atleast_1d(rows["t_s"])
        c = np.stack([np.atleast_1d(rows[n]) for n in names if n != "t_s"], 1)
        d = np.diff(t)
        if t.size < 2 or (d <= 0).any() or np.ptp(d) > 1e-6 * max(1.0, d.mean()):
            raise ValueError(f"{path}: column t_s must increase in equal steps (one row per control tick)")
        dt = float(d.mean())
    else:
        raise ValueError(f"trajectory file {path}: expected .npz or .csv")
    if not (np.isfinite(dt) and 0.001 <= dt <= 1.0):
        raise ValueError(f"{path}: control_dt = {dt} s: expected 0.001 .. 1 s")
    from ..robot.checks import plausible_commands

    return plausible_commands(_check_commands(c, str(path)), str(path)), dt


def save_trajectory(path, commands, control_dt: float) -> None:
    c = _check_commands(np.asarray(commands, np.float64), str(path))
    np.savez(path, commands=c, control_dt=float(control_dt))


#: the decoders of :class:`CPGSource` (those of :func:`cpgjax.tasks.walking.network_walk`)
LIVE_DECODERS = ("sliding", "cycle", "phase")


class CPGSource:
    """A CPG simulated live: the engine advances in chunks of ``lookahead_ms`` (in a background thread, ahead
    of the driver), and each tick's value is the decoded motor spikes of the coding window (``code.window_ms``,
    20 ms) ending at that tick (``theta = n / N * pi``, in degrees): the same numbers as decoding a batch run.

    Args:
      cpg: a built :class:`cpgjax.CPG` (its motor weights are what gets decoded), or None for the default.
      tonic_hz: tonic drive rate (None: the config's initial rate); :meth:`set_tonic` changes it live.
      code: the population code (default: N = 25 per joint, 20 ms windows).
      x64: float64 engine (NEST arithmetic) instead of float32.
      smoothing: optional time constant (windows) of an exponential moving average of the decoded angles,
        the same average as :meth:`PopulationCode.decode`'s, carried from tick to tick.
      lookahead_ms: the engine advances this much per call (one call per tick costs ~1 ms of overhead each,
        so 100 ms chunks are ~1.2-1.4x faster than 20 ms ones); a tonic change then acts within
        ``2 * lookahead_ms`` (the queue holds up to two chunks).
      background: simulate in a background thread, ahead of the driver (the engine releases the GIL, so it
        runs on the second core while the driver keeps its schedule); False: inline, when the queue is empty.
      period_curve: ``{rate Hz: period ms}`` of the CPG (a learned walking CPG carries one,
        :func:`cpgjax.tasks.walking.load_walk_cpg`): the decoding window then follows the period at the tonic
        rate (:func:`cpgjax.tasks.walking.window_for_rate`, base 250 Hz), as the pattern is time-normalised.
        None: a fixed ``code.window_ms``.
      decoder: ``sliding`` (the window ending at each tick, as above) or ``cycle``: the windows of the
        pattern's encoding counted from each cycle onset (the first H0 spike after a T0 spike, seen live),
        the line through their angles read one window late (:func:`cpgjax.tasks.walking.decode_aligned`,
        causal: the same commands as :func:`cpgjax.tasks.walking.network_walk` decodes from a batch run of the
        same network; a tonic change starts windows of the new length where it acts); no smoothing then; or
        ``phase``: the same with every phase's onset as an anchor (the first H_k spike after a T_k spike), each
        phase's windows following that phase's own duration at the rate in force (``phase_curve``), as
        :func:`cpgjax.tasks.walking.network_walk` decodes with ``decoder="phase"``.
      window_scale: the encoded window over ``code.window_ms`` (:func:`cpgjax.tasks.walking.window_scale`).
      phase_curve: ``decoder="phase"``: each phase's duration per rate (:func:`cpgjax.tasks.walking.phase_curve`;
        None: measured here, the NPG alone simulated, as ``network_walk`` measures it).
    ``rtf``: simulated time / compute time so far (the real-time factor); ``compute_s``, ``sim_ms``.
    """

    def __init__(self, cpg=None, *, tonic_hz: float | None = None, code=None, x64: bool = False,
                 smoothing: float | None = None, lookahead_ms: float = 100.0, background: bool = True,
                 period_curve: dict | None = None, decoder: str = "sliding", window_scale: float = 1.0,
                 phase_curve: dict | None = None):
        self.cpg = cpg if cpg is not None else build_cpg(CPGConfig())
        cfg = self.cpg.config
        self.code = code or PopulationCode.of(cfg)
        if (self.code.n_joints, self.code.neurons_per_joint) != (cfg.n_joints, cfg.neurons_per_joint):
            raise ValueError(f"population code {self.code.n_joints} x {self.code.neurons_per_joint} does not "
                             f"match the CPG's motor pool {cfg.n_joints} x {cfg.neurons_per_joint}")
        if cfg.n_joints != allbot.N_SERVOS:
            raise ValueError(f"the ALLBOT needs a CPG with {allbot.N_SERVOS} joints; this one has {cfg.n_joints}")
        if np.isfinite(cfg.tonic_stop):
            raise ValueError("CPGSource drives the tonic input live: use a config without tonic_stop")
        self.h = cfg.resolution
        rate0 = cfg.tonic.rates[0] if tonic_hz is None else float(tonic_hz)
        inputs = self.cpg.inputs(0.0)  # tonic generator 0 (regular) is filled live; starter spike kept
        inputs.horizon_ms = None  # the drive is extended live, tick by tick: no fixed horizon
        self.kind = cfg.tonic_kind
        if self.kind == "regular":
            from ..cpg.builder import tonic_seed

            self.drive = RegularDrive(rate0, self.h, jitter=cfg.tonic_jitter, seed=tonic_seed(cfg))
        else:
            self.drive = None
            inputs.poisson[0] = dataclasses.replace(inputs.poisson[0], schedule=RateSchedule.constant(rate0))
        if decoder not in LIVE_DECODERS:
            raise ValueError(f"decoder {decoder!r}: the live source decodes with one of {LIVE_DECODERS}")
        if decoder != "sliding" and smoothing is not None:
            raise ValueError(f"the {decoder} decoder draws the line through its windows' angles: no smoothing "
                             f"(smoothing = {smoothing!r}); pass smoothing=None")
        if not (is_finite(window_scale) and 0.5 < window_scale < 2.0):
            raise ValueError(f"window_scale = {window_scale!r}: expected the encoded window over the code's, near 1")
        self.decoder, self.window_scale = decoder, float(window_scale)
        self.period_curve = period_curve
        self.window_ms = self._window(rate0)
        self.tonic_hz = rate0
        self._rates = [(0.0, self.window_ms, rate0)]  # (time the rate acts from, its window, the rate)
        self._onsets: list = []  # (time, phase) of the phase onsets seen (cycle decoder: phase 0 only)
        K = cfg.n_phases if decoder == "phase" else 1
        self._t_last, self._armed = [-np.inf] * K, [True] * K  # a phase's onset: its first H spike after a T spike
        if decoder == "phase":
            from ..tasks.walking import phase_curve as _phase_curve

            if period_curve is None:
                raise ValueError("decoder 'phase' follows each phase's duration across rates: pass period_curve "
                                 "(and phase_curve) of the walking CPG")
            self.phase_curve = phase_curve if phase_curve is not None else _phase_curve(cfg)
            bad = [r for r, d in self.phase_curve.items() if len(d) != cfg.n_phases]
            if bad:
                raise ValueError(f"phase_curve at {bad} Hz: expected {cfg.n_phases} phase durations per rate")
        record = {"sliding": "motor", "cycle": ["motor", "H0", "T0"],
                  "phase": ["motor"] + [f"{x}{k}" for x in "HT" for k in range(K)]}[decoder]
        self.sim = Simulator(self.cpg.net, inputs, record_spikes=record, x64=x64,
                             key=jax.random.key(cfg.seed) if inputs.poisson else None)
        self.m = self.sim.static.block
        self.motor0 = int(self.cpg.indices("motor")[0])
        self.code.smoothing_alpha(smoothing)  # checked here
        self._smoothing = smoothing
        self._recent = (np.zeros(0, np.int64), np.zeros(0))
        self._last = None
        self.compute_s = 0.0
        self.sim_ms = 0.0
        self.motor_spikes = 0  # motor spikes simulated so far (a source with none has nothing to play)
        if not lookahead_ms > 0:
            raise ValueError(f"lookahead_ms = {lookahead_ms} must be > 0")
        self.lookahead_ms, self.background = float(lookahead_ms), bool(background)
        self._dt_ms = None
        self._ticks = 1
        self._queue = collections.deque()
        self._cv = threading.Condition()
        self._thread = None
        self._error = None
        self._closed = False

    def _window(self, tonic_hz: float) -> float:
        if self.period_curve is None:
            return self.code.window_ms * self.window_scale
        from ..tasks.walking import window_for_rate

        return window_for_rate(self.period_curve, tonic_hz, window_ms=self.code.window_ms) * self.window_scale

    def set_tonic(self, tonic_hz: float):
        """Tonic drive rate (Hz) from the next simulated chunk on (see ``lookahead_ms``); a regular drive's
        new rate acts one engine window (1 ms) into it, since the engine already holds the input spikes of
        its next window."""
        tonic_hz = float(tonic_hz)
        if self.drive is not None:
            self.drive.rate = tonic_hz
        else:
            if not (np.isfinite(tonic_hz) and tonic_hz >= 0):
                raise ValueError(f"tonic rate {tonic_hz} Hz must be finite and >= 0")
            p = self.sim.inputs.poisson[0]
            t, s = self.sim.t_ms, p.schedule
            keep = [i for i, x in enumerate(s.times) if x < t]
            sched = RateSchedule(tuple(s.times[i] for i in keep) + (t,), tuple(s.rates[i] for i in keep)
                                 + (tonic_hz,)) if t > 0 else RateSchedule.constant(tonic_hz)
            self.sim.inputs.poisson[0] = dataclasses.replace(p, schedule=sched)
        self.window_ms = self._window(tonic_hz)
        self.tonic_hz = tonic_hz
        # the new rate acts from the next chunk, one engine window into it (the engine holds its next window)
        self._rates.append((self.sim.t_ms + self.m * self.h, self.window_ms, tonic_hz))

    def speed_up(self, factor: float):
        self.set_tonic(self.tonic_hz * factor)

    def describe(self) -> str:
        return f"live CPG, tonic {self.tonic_hz:.1f} Hz ({self.kind})"

    def warm_up(self, ms: float = 1200.0, dt: float = allbot.CONTROL_DT_S) -> None:
        """Compile and run the first ``ms`` (a CPG cycle sizes the engine's buffers; it is then running)."""
        for _ in range(max(1, int(round(ms / (dt * 1000.0))))):
            self.next(dt)

    @property
    def rtf(self) -> float:
        return self.sim_ms / 1000.0 / self.compute_s if self.compute_s else float("inf")

    def _simulate(self, dt_ms: float) -> list:
        """Advance the engine by ``lookahead`` ticks of ``dt_ms`` and decode each tick's window."""
        t_start = time.perf_counter()
        ticks = self._ticks
        steps = int(round(dt_ms / self.h)) * ticks
        if self.drive is not None:
            # tonic spikes up to the end of the window the engine preloads after this run
            need = int(round(self.sim.t_ms / self.h)) + steps + self.m
            new = self.drive.advance(need - self.drive.step)
            if new.size:
                self.sim.set_generator_spikes(0, new, replace=False)
        t0_chunk = self.sim.t_ms
        r = self.sim.run(dt_ms * ticks)
        ms, mt = (r.senders, r.times) if self.decoder == "sliding" else r.of("motor")
        self.motor_spikes += int(ms.size)
        ids = np.concatenate([self._recent[0], ms - self.motor0])
        ts = np.concatenate([self._recent[1], mt])
        ends = t0_chunk + (np.arange(ticks) + 1) * dt_ms
        if self.decoder != "sliding":
            out = self._decode_aligned(r, ids, ts, dt_ms, ticks)
            starts = [t for t, k in self._onsets if k == 0]
            keep = ts >= (starts[-3] if len(starts) >= 3 else self.sim.t_ms - 5000.0)
        else:
            raw = np.array([self.code.angles_in(ids, ts, t - self.window_ms, t) for t in ends])
            theta, self._last = self.code.smooth(raw, self._smoothing, self._last)  # carried from chunk to chunk
            out = list(np.degrees(theta))
            keep = ts > self.sim.t_ms - max(self.window_ms, self.code.window_ms)
        self._recent = (ids[keep], ts[keep])
        self.compute_s += time.perf_counter() - t_start
        self.sim_ms += dt_ms * ticks
        return out

    def _decode_aligned(self, r, ids, ts, dt_ms: float, ticks: int) -> list:
        """The cycle (or phase) decoder's commands at this chunk's ``ticks`` ticks: new phase onsets from the
        chunk's H and T spikes (each phase's first H spike after its T spike; the cycle decoder: phase 0's), then
        :func:`~cpgjax.tasks.walking.decode_aligned` over the last cycles' spikes (on the tick grid from an origin
        before them; only the chunk's ticks kept), with the anchors :func:`~cpgjax.tasks.walking.network_walk`
        gives the same run."""
        from ..tasks.walking import aligned_anchors, decode_aligned

        ev = []
        for k in range(len(self._armed)):  # a T before an H at one time
            ev += [(float(t), 0, k) for t in r.of(f"T{k}")[1]] + [(float(t), 1, k) for t in r.of(f"H{k}")[1]]
        for t, is_h, k in sorted(ev):
            if not is_h:
                self._t_last[k], self._armed[k] = t, True
            elif self._armed[k] and t > self._t_last[k]:
                self._onsets.append((t, k))
                self._armed[k] = False
        starts = [i for i, (_, k) in enumerate(self._onsets) if k == 0]
        self._onsets = self._onsets[starts[-4]:] if len(starts) >= 4 else self._onsets
        t_end = self.sim.t_ms
        if not self._onsets:
            return [np.full(self.code.n_joints, allbot.NEUTRAL_DEG)] * ticks
        times = np.array([x[0] for x in self._rates])
        wins = np.array([x[1] for x in self._rates])
        rates = np.array([x[2] for x in self._rates])
        seg_of = lambda t: np.maximum(np.searchsorted(times, t, side="right") - 1, 0)  # noqa: E731
        win_at = lambda t: wins[seg_of(t)]  # noqa: E731
        origin = np.floor((min(self._onsets[0][0], ts.min(initial=t_end)) - 1.0) / dt_ms) * dt_ms
        on = np.array([t for t, _ in self._onsets])
        ph = np.array([k for _, k in self._onsets], np.int64)
        changes = times[(times > origin) & (times < t_end)]
        a, aw, kw = aligned_anchors(on, ph, changes, lambda t: rates[seg_of(t)], win_at,
                                    pcurve=self.phase_curve if self.decoder == "phase" else None,
                                    window_scale=self.window_scale, code_window_ms=self.code.window_ms)
        n_t = int(round((t_end - origin) / dt_ms))
        cmd = decode_aligned(ids, ts - origin, a - origin, dt_ms, n_t, lambda t: win_at(t + origin), self.code,
                             anchor_window_ms=aw, **kw)
        return list(cmd[-ticks:])

    def _worker(self, dt_ms: float):
        try:
            while not self._closed:
                with self._cv:
                    while len(self._queue) >= 2 * self._ticks and not self._closed:
                        self._cv.wait(0.1)
                if self._closed:
                    return
                out = self._simulate(dt_ms)
                with self._cv:
                    self._queue.extend(out)
                    self._cv.notify_all()
        except BaseException as e:  # noqa: BLE001 - handed to the consumer
            with self._cv:
                self._error = e
                self._cv.notify_all()

    def next(self, dt: float) -> np.ndarray:
        dt_ms = dt * 1000.0
        if self._dt_ms is None:
            steps = int(round(dt_ms / self.h))
            if steps % self.m or abs(steps * self.h - dt_ms) > 1e-6:
                raise ValueError(f"control tick {dt_ms} ms must be a multiple of the engine window "
                                 f"{self.m * self.h} ms")
            self._dt_ms = dt_ms
            self._ticks = max(1, int(round(self.lookahead_ms / dt_ms)))
            if self.background:
                self._thread = threading.Thread(target=self._worker, args=(dt_ms,), name="cpgjax-live-cpg",
                                                daemon=True)
                self._thread.start()
        elif abs(dt_ms - self._dt_ms) > 1e-9:
            raise ValueError(f"control tick changed from {self._dt_ms} to {dt_ms} ms")
        if not self.background:
            if not self._queue:
                self._queue.extend(self._simulate(dt_ms))
            return self._queue.popleft()
        with self._cv:
            while not self._queue and self._error is None:
                self._cv.wait(1.0)
            if self._error is not None:
                raise self._error
            a = self._queue.popleft()
            self._cv.notify_all()
        return a

    def close(self):
        """Stop the background simulation (it is a daemon thread: exiting Python also ends it)."""
        self._closed = True
        with self._cv:
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)


#: PFN->motor weight that makes a resting NEST-default motor neuron fire exactly one spike (~3.7 ms after the
#: PFN spike): 1000 pA gives none, 3000 pA two (tests/test_sources.py pins this); the constructed readout's own
READOUT_WEIGHT_PA: float = _readout.WEIGHT_PA


def gait_readout_weights(cpg, kind: str = "walk", *, warmup_cycles: int = 2, weight: float = READOUT_WEIGHT_PA):
    """PFN->motor weights ``(n_pfn, n_motor)`` under which the CPG's motor pool plays gait ``kind`` once
    per CPG cycle, for a live-CPG deployment before any training: **constructed, not learned**.

    One reference run (``warmup_cycles`` + 1 cycles at the config's tonic rate) gives each PFN neuron's spike
    time in the cycle (each fires once per cycle). The cycle is cut into coding windows; for window ``w`` the
    gait's commands at phase ``(w + 1/2) / n_windows`` give spike counts ``n_i`` (``theta = n / N * pi``), and
    the PFN neuron firing closest to the window's middle gets ``weight`` onto the first ``n_i`` motor neurons of
    each joint i. The decoded trajectory then follows the gait with the CPG's period: a faster tonic drive
    gives a faster gait. Returns ``(weights, info)`` with the period and the windows' target counts.
    """
    from ..cpg.analysis import cycle_onsets

    cfg = cpg.config
    P0 = float(sum(cfg.phase_durations))
    T = (warmup_cycles + 1.6) * P0 * 1.3
    r = Simulator(cpg.net, cpg.inputs(T), record_spikes=["npg", "pfn"]).run(T)
    starts = cycle_onsets(r, cpg)
    if starts.size < warmup_cycles + 2:
        raise RuntimeError(f"the CPG did not oscillate in the reference run ({starts.size} cycles in {T:.0f} ms)")
    a, b = starts[warmup_cycles], starts[warmup_cycles + 1]
    period = b - a
    pfn = cpg.indices("pfn")
    sel = (r.times > a) & (r.times <= b) & np.isin(r.senders, pfn)
    ids, ts = r.senders[sel], r.times[sel] - a
    N, code_w = cfg.neurons_per_joint, PopulationCode.of(cfg).window_ms
    n_w = max(1, int(period // code_w))  # bursts exactly one coding window apart (the last window is shorter)
    target = gaits.commands_at_phase((np.arange(n_w) + 0.5) / (period / code_w), kind)
    counts = np.rint(np.radians(target) / np.pi * N).astype(int)
    W = np.zeros((pfn.size, cfg.n_motor))
    row_of = {int(g): i for i, g in enumerate(pfn)}
    used = []
    for w in range(n_w if ids.size else 0):
        k = int(np.argmin(np.abs(ts - ((w + 0.5) * code_w - 3.7))))  # motor spike ~3.7 ms after the PFN spike
        used.append(ts[k])
        for i in range(cfg.n_joints):
            W[row_of[int(ids[k])], i * N: i * N + counts[w, i]] = weight
    return W, dict(period_ms=period, n_windows=n_w, counts=counts, pfn_times_ms=np.asarray(used))
