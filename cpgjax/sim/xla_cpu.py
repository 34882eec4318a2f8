"""One-kernel loops on XLA:CPU: the setting that lets a simulation chunk run without XLA's cost per op.

XLA:CPU runs a compiled program as a sequence of *thunks*, one per fused op, each dispatched by its runtime:
about 0.3 us apiece on this project's 2-core machines, which is most of a 0.1 ms step of a small network
(the 1k-neuron random network ran ~50 thunks per step, 18 us). XLA also has a pass that compiles a whole
``while`` loop as one kernel (``small-while-loop-hoisting``, for loops whose body accesses fewer bytes than
the backend option ``xla_cpu_small_while_loop_byte_threshold``, off by default in this jax). Such a kernel
runs on one thread and pays no dispatch. A loop that holds a scatter is never hoisted, so the engine's
one-kernel mode delivers spikes by loops of scalar updates instead (:func:`cpgjax.sim.delivery.deliver_loop`).

XLA reads this option once per process, from ``XLA_FLAGS``, when the CPU backend starts, and it cannot be
set per compilation; its pass can be switched *off* per compilation. So importing cpgjax adds the option to
``XLA_FLAGS`` (unless it is there already, or ``$CPGJAX_KEEP_XLA_FLAGS`` is set), and a program whose loops run
better on XLA's thread pool can compile with :data:`THREADED` instead. The batched trainer's epoch keeps the
one-kernel loops: its batch is split over the devices, one kernel per device and core. If a jax
computation ran before cpgjax was imported, the option comes too late for this process: the simulator then
keeps its scatter kernels (:func:`one_kernel_loops` is False) and this module warns once.
"""
from __future__ import annotations

import os
import re
import warnings

OPTION = "xla_cpu_small_while_loop_byte_threshold"
#: large enough for every engine chunk measured (the 10k-neuron / 10M-synapse network's needs ~1e7)
THRESHOLD = 10**12
#: ``compiler_options`` for a jit whose loops should stay on XLA's thread pool
THREADED = {"xla_disable_hlo_passes": "small-while-loop-hoisting"}


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(getattr(xla_bridge, "_backends", {}))
    except Exception:  # a jax without this internal: assume the worst (the option may have come too late)
        return True


def _threshold_in(flags: str) -> int | None:
    """The threshold given in an ``XLA_FLAGS`` string, or None."""
    m = re.search(r"--xla_backend_extra_options=(\S*)", flags)
    if not m:
        return None
    for entry in m.group(1).split(","):
        key, _, value = entry.partition("=")
        if key == OPTION:
            try:
                return int(value)
            except ValueError:
                return None
    return None


def _setup() -> bool:
    """Add the option to ``XLA_FLAGS`` where possible; returns whether this process has it."""
    flags = os.environ.get("XLA_FLAGS", "")
    given = _threshold_in(flags)
    if given is not None:  # the user's own setting wins
        return given > 0
    if os.environ.get("CPGJAX_KEEP_XLA_FLAGS") or "--xla_backend_extra_options=" in flags:
        return False  # other backend options of the user's: not merged into, to stay out of their way
    if _backend_started():
        warnings.warn("cpgjax: a jax computation ran before cpgjax was imported, so XLA:CPU's one-kernel loops "
                      f"({OPTION}) cannot be enabled in this process; the simulator keeps its scatter kernels "
                      "(slower on small networks). Import cpgjax first, or set XLA_FLAGS="
                      f"--xla_backend_extra_options={OPTION}={THRESHOLD}", RuntimeWarning, stacklevel=3)
        return False
    os.environ["XLA_FLAGS"] = f"{flags} --xla_backend_extra_options={OPTION}={THRESHOLD}".strip()
    return True


_ACTIVE = _setup()


def one_kernel_loops() -> bool:
    """Whether XLA:CPU compiles this process's loops (those without scatters) as one kernel each."""
    return _ACTIVE
