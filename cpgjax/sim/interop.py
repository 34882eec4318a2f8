"""NEST-shaped interchange: simulate a network given as NEST-named arrays, and build cpgjax networks in NEST.

* :func:`simulate` - a network as plain dictionaries, simulated by cpgjax; returns NEST's spike-recorder
  layout ``{"senders", "times"}``.
* :func:`simulate_nest` - the same dictionaries simulated by the real NEST (``pip install nest-simulator``),
  same return layout: the reference for equivalence checks.
* :func:`to_nest` - build a cpgjax :class:`~cpgjax.sim.network.Network` (e.g. the whole CPG) and its
  :class:`~cpgjax.sim.inputs.Inputs` in a running NEST kernel.

Conventions: ``pre``, ``post``, ``target`` are 0-based indices into the neuron arrays; generator
``source`` indices are 0-based into ``spike_times``. ``senders`` are NEST node ids, i.e. ``index + 1``
(NEST numbers the neurons 1..N when they are created first, as both functions here do). Events are
sorted by time, then sender. ``times`` are the step stamps in ms.
"""
from __future__ import annotations

import numpy as np

from .engine import Simulator
from .inputs import Inputs, times_to_stamps
from .network import Network, check_connections, delay_to_steps
from .neuron import NEST_DEFAULTS, PARAM_NAMES, LIFParams, validate_params

_CONN_FIELDS = ("pre", "post", "weight", "delay")
_GEN_FIELDS = ("source", "target", "weight", "delay")


def _neurons(neurons: dict) -> LIFParams:
    if not isinstance(neurons, dict) or not neurons:
        raise ValueError("neurons must be a non-empty dict of per-neuron arrays named as NEST names them")
    unknown = sorted(set(neurons) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"neurons: unknown field(s) {unknown}; expected a subset of {list(PARAM_NAMES)}")
    lengths = {k: np.size(v) for k, v in neurons.items()}
    n = max(lengths.values())
    for k, v in neurons.items():
        if np.ndim(v) != 1:
            raise ValueError(f"neurons[{k!r}] must be a 1-D array, got shape {np.shape(v)}")
        if lengths[k] != n:
            raise ValueError(f"neurons: arrays of unequal length {lengths}")
    fields = {}
    for k in PARAM_NAMES:
        if k in neurons:
            fields[k] = np.asarray(neurons[k], np.float64).copy()
        else:
            fields[k] = np.full(n, NEST_DEFAULTS[k])
    # a missing V_m is NEST's default -70 mV even when E_L is given: NEST keeps V_m where it is when E_L changes
    # (nest.Create("iaf_psc_alpha", params={"E_L": -80.0}) has V_m = -70), as make_params does
    p = LIFParams(**fields)
    validate_params(p, "neurons")
    return p


def _require(d: dict, fields, where: str) -> dict:
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be a dict with fields {list(fields)}")
    missing = [f for f in fields if f not in d]
    if missing:
        raise ValueError(f"{where}: missing field(s) {missing}")
    return {f: np.asarray(d[f]) for f in fields}


def build(neurons: dict, connections: dict | None, generators: dict | None, resolution: float = 0.1,
          *, round_offgrid: bool = False) -> tuple[Network, Inputs]:
    """Validate NEST-shaped dictionaries and turn them into a cpgjax network and inputs."""
    if not (np.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution = {resolution} ms must be > 0")
    params = _neurons(neurons)
    n = params.n
    c = _require(connections or {f: [] for f in _CONN_FIELDS}, _CONN_FIELDS, "connections")
    check_connections(c["pre"], c["post"], c["weight"], np.ones(np.shape(c["delay"])), n_pre=n, n_post=n)
    d = delay_to_steps(c["delay"], resolution, where="connections['delay']", round_offgrid=round_offgrid) \
        if np.size(c["delay"]) else np.zeros(0, np.int32)
    net = Network(params, c["pre"].astype(np.int32), c["post"].astype(np.int32), c["weight"].astype(np.float64),
                  d, resolution, {"neurons": (0, n)})
    inputs = Inputs()
    if generators:
        if "spike_times" not in generators:
            raise ValueError("generators: missing field 'spike_times' (a list of arrays in ms, one per generator)")
        times = list(generators["spike_times"])
        g = _require(generators, _GEN_FIELDS, "generators")
        check_connections(g["source"], g["target"], g["weight"], np.ones(np.shape(g["delay"])),
                          n_pre=len(times), n_post=n, where="generators", pre_name="source", post_name="target")
        gd = delay_to_steps(g["delay"], resolution, where="generators['delay']", round_offgrid=round_offgrid) \
            if np.size(g["delay"]) else np.zeros(0, np.int32)
        from .inputs import SpikeGenerator

        for i, t in enumerate(times):
            m = g["source"] == i
            inputs.spike_generators.append(SpikeGenerator(
                times_to_stamps(t, resolution, round_offgrid=round_offgrid, where=f"generators['spike_times'][{i}]"),
                g["target"][m].astype(np.int32), g["weight"][m].astype(np.float64), gd[m]))
    return net, inputs


def _as_dict(res, record_v):
    out = {"senders": res.senders + 1, "times": res.times}
    if record_v is not None:
        out["V_m"] = res.v
        out["V_times"] = res.v_times
    return out


def simulate(neurons: dict, connections: dict, generators: dict | None, t_sim: float, resolution: float = 0.1,
             x64: bool = True, *, record_v=None, round_offgrid: bool = False, chunk_steps: int = 1000) -> dict:
    """Simulate a NEST-shaped network with cpgjax: NEST-named dictionaries in, NEST's spike-recorder dictionary
    out (``{"senders", "times"}``). For a cpgjax :class:`~cpgjax.sim.network.Network` and a :class:`SimResult`, see
    :func:`cpgjax.run_network`.

    Args:
      neurons: per-neuron arrays named as NEST names them (``C_m, E_L, I_e, V_th, V_reset, tau_m, t_ref,
        tau_syn_ex, tau_syn_in, V_min, V_m``); missing fields take NEST's defaults.
      connections: arrays ``pre, post`` (0-based), ``weight`` (pA), ``delay`` (ms).
      generators: ``spike_times`` (list of arrays, ms) and arrays ``source, target, weight, delay``; or None.
      t_sim: simulated time, ms. resolution: step, ms. x64: float64 (NEST arithmetic) or float32.
      record_v: optional neuron indices whose V_m is returned each step (``V_m`` ``(T, n)``, ``V_times``).
    Returns:
      ``{"senders": node ids (index + 1), "times": stamps in ms}`` sorted by time then sender.
    """
    net, inputs = build(neurons, connections, generators, resolution, round_offgrid=round_offgrid)
    sim = Simulator(net, inputs, record_spikes="all", record_v=record_v, x64=x64, chunk_steps=chunk_steps)
    return _as_dict(sim.run(t_sim), record_v)


def _nest():
    try:
        import nest  # noqa: F401
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("NEST is not installed: pip install nest-simulator (or the 'test' extra)") from e
    return nest


def to_nest(net: Network, inputs: Inputs | None = None) -> dict:
    """Build ``net`` and ``inputs`` in the running NEST kernel (resolution must already be set).

    Neurons are created first (node ids ``1..N`` on a fresh kernel). Returns a dict with the NodeCollection
    ``neurons`` and the created generators. Poisson drives with a rate schedule become
    ``inhomogeneous_poisson_generator``s; DC inputs ``dc_generator``s.
    """
    nest = _nest()
    res = nest.resolution
    if abs(res - net.resolution) > 1e-12:
        raise ValueError(f"NEST resolution {res} ms differs from the network's {net.resolution} ms")
    p = net.params
    nodes = nest.Create("iaf_psc_alpha", net.n)
    nodes.set({k: getattr(p, k).tolist() for k in PARAM_NAMES})
    ids = np.asarray(nodes.tolist(), np.int64)
    if net.n_synapses:
        nest.Connect(ids[net.pre], ids[net.post], "one_to_one",
                     {"synapse_model": "static_synapse", "weight": net.weight,
                      "delay": net.delay.astype(np.float64) * res})
    out = {"neurons": nodes, "spike_generators": [], "poisson_generators": [], "dc_generators": []}
    inputs = inputs or Inputs()
    for g in inputs.spike_generators:
        sg = nest.Create("spike_generator", params={"spike_times": (g.stamps[g.stamps >= 1] * res).tolist()})
        if g.targets.size:
            nest.Connect(np.full(g.targets.size, sg.tolist()[0]), ids[g.targets], "one_to_one",
                         {"weight": g.weights, "delay": g.delays.astype(np.float64) * res})
        out["spike_generators"].append(sg)
    for pd in inputs.poisson:
        times, rates = np.asarray(pd.schedule.times), np.asarray(pd.schedule.rates)
        if times.size == 1:
            pg = nest.Create("poisson_generator", params={"rate": float(rates[0])})
        else:
            t = np.maximum(times, res)
            pg = nest.Create("inhomogeneous_poisson_generator",
                             params={"rate_times": t.tolist(), "rate_values": rates.tolist()})
        nest.Connect(np.full(pd.targets.size, pg.tolist()[0]), ids[pd.targets], "one_to_one",
                     {"weight": pd.weights, "delay": pd.delays.astype(np.float64) * res})
        out["poisson_generators"].append(pg)
    for dc in inputs.dc:
        params = {"amplitude": dc.amplitude, "start": float(dc.start)}
        if np.isfinite(dc.stop):
            params["stop"] = float(dc.stop)
        dg = nest.Create("dc_generator", params=params)
        nest.Connect(dg, nodes[dc.targets.tolist()] if dc.targets.size < net.n else nodes)
        out["dc_generators"].append(dg)
    return out


def simulate_nest(neurons: dict, connections: dict, generators: dict | None, t_sim: float, resolution: float = 0.1,
                  *, record_v=None, threads: int = 1, round_offgrid: bool = False) -> dict:
    """The reference: the same dictionaries as :func:`simulate`, simulated by NEST (fresh kernel)."""
    net, inputs = build(neurons, connections, generators, resolution, round_offgrid=round_offgrid)
    return run_in_nest(net, inputs, t_sim, record_v=record_v, threads=threads)


def run_in_nest(net: Network, inputs: Inputs | None, t_sim: float, *, record_v=None, threads: int = 1,
                record=None) -> dict:
    """Reset NEST, build ``net`` with :func:`to_nest`, simulate ``t_sim`` ms; spike-recorder layout out."""
    nest = _nest()
    nest.set_verbosity("M_ERROR")
    nest.ResetKernel()
    nest.SetKernelStatus({"resolution": net.resolution, "local_num_threads": int(threads), "print_time": False})
    h = to_nest(net, inputs)
    nodes = h["neurons"]
    sr = nest.Create("spike_recorder")
    nest.Connect(nodes if record is None else nodes[np.asarray(record).tolist()], sr)
    mm = None
    if record_v is not None:
        mm = nest.Create("multimeter", params={"record_from": ["V_m"], "interval": net.resolution})
        nest.Connect(mm, nodes[np.asarray(record_v).tolist()])
    nest.Simulate(float(t_sim))
    ev = sr.get("events")
    s, t = np.asarray(ev["senders"], np.int64), np.asarray(ev["times"], np.float64)
    o = np.lexsort((s, t))
    out = {"senders": s[o], "times": t[o]}
    if mm is not None:
        e = mm.get("events")
        ms, mt, mv = np.asarray(e["senders"]), np.asarray(e["times"]), np.asarray(e["V_m"])
        rv = np.asarray(record_v)
        steps = np.unique(mt)
        V = np.full((steps.size, rv.size), np.nan)
        col = {int(i) + 1: j for j, i in enumerate(rv)}
        row = np.searchsorted(steps, mt)
        V[row, [col[int(x)] for x in ms]] = mv
        out["V_m"], out["V_times"] = V, steps
    return out
