"""cpgjax: spiking central pattern generators in JAX.

Public API (small on purpose):

* neurons and networks: :func:`make_params`, :class:`LIFParams`, :class:`Network`, :class:`NetworkBuilder`
* inputs: :class:`Inputs`, :class:`RateSchedule`
* simulation: :class:`Simulator`, :func:`run_network`, :class:`SimResult`, :func:`one_kernel_loops`
* the CPG: :class:`CPGConfig`, :func:`build_cpg`, :class:`CPG`, and :mod:`cpgjax.analysis`
* NEST interchange: :mod:`cpgjax.interop`
* spikes <-> joint angles: :class:`PopulationCode`; the robot: :mod:`cpgjax.robot`
"""
from .xla_cpu import one_kernel_loops  # first: sets XLA:CPU's one-kernel loops before jax starts its backend
from .coding import PopulationCode
from .cpg import CPG, CPGConfig, build_cpg
from .engine import SimResult, Simulator, run_network
from .inputs import Inputs, RateSchedule
from .network import Network, NetworkBuilder
from .neuron import NEST_DEFAULTS, LIFParams, make_params

__all__ = [
    "CPG", "CPGConfig", "build_cpg", "SimResult", "Simulator", "run_network", "one_kernel_loops", "Inputs",
    "RateSchedule", "Network", "NetworkBuilder", "NEST_DEFAULTS", "LIFParams", "make_params", "PopulationCode",
]
__version__ = "0.1.0"
