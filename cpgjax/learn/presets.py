"""The network and training settings cpgjax recommends (the lever study in ``benchmarks/README.md``), and the
cycles it judges: one place for the presets the command line, the walking task and the benchmarks share."""
from __future__ import annotations


def recommended():
    """The network and training settings the benchmarks found best (benchmarks/README.md, lever table)."""
    from ..cpg.builder import CPGConfig
    from .resume import ReSuMe
    from .config import TrainConfig

    cfg = CPGConfig(pfn_size=1000, w_drive=(200.0, 1100.0))
    rule = ReSuMe(a_when="count_wrong", tau_d=8.0, tau_l=8.0, pre_time="emission")
    return cfg, TrainConfig(rule=rule, optimizer="sgd", learning_rate=1.0, motor_state="carry", epochs=300,
                            skip_cycles=5, train_cycles=3, neuron_freeze=6, hold_ms=1.5, margin_mv=0.2,
                            aim_gap_ms=3.0, end_guard_ms=1.0)


#: judged cycles: after the NPG's start-up transient (cycles 0-4 differ in phase timing by up to 7 ms; from
#: cycle 5 on the regular drive locks the network into a periodic orbit; training uses cycles 5-7, and cycle 5
#: of a continuous run still starts from the start-up cycle 4). Cycles 1-5 are reported apart.
JUDGED = range(6, 10)
