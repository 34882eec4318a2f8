"""cpgjax: spiking central pattern generators in JAX.

Public API (small on purpose):

* neurons and networks: :func:`make_params`, :class:`LIFParams`, :class:`Network`, :class:`NetworkBuilder`
* inputs: :class:`Inputs`, :class:`RateSchedule`
* simulation: :class:`Simulator`, :func:`run_network`, :class:`SimResult`, :func:`one_kernel_loops`
* the CPG: :class:`CPGConfig`, :func:`build_cpg`, :class:`CPG`, and ``cpgjax.analysis`` (:mod:`cpgjax.cpg.analysis`)
* NEST interchange: ``cpgjax.interop`` (:mod:`cpgjax.sim.interop`)
* spikes <-> joint angles: :class:`PopulationCode`; the robot: :mod:`cpgjax.robot`
"""
from .sim.xla_cpu import one_kernel_loops  # first: sets XLA:CPU's one-kernel loops before jax starts its backend
from .cpg.coding import PopulationCode
from .cpg.builder import CPG, CPGConfig, build_cpg
from .sim.engine import SimResult, Simulator, run_network
from .sim.inputs import Inputs, RateSchedule
from .sim.network import Network, NetworkBuilder
from .sim.neuron import NEST_DEFAULTS, LIFParams, make_params
from .cpg import analysis  # public modules, importable as cpgjax.analysis / cpgjax.interop attributes
from .sim import interop

__all__ = [
    "CPG", "CPGConfig", "build_cpg", "SimResult", "Simulator", "run_network", "one_kernel_loops", "Inputs",
    "RateSchedule", "Network", "NetworkBuilder", "NEST_DEFAULTS", "LIFParams", "make_params", "PopulationCode",
    "analysis", "interop",
]
__version__ = "0.1.0"
