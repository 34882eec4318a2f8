"""The network and training settings cpgjax recommends (the lever study in ``benchmarks/README.md``), and the
cycles it judges: one place for the presets the command line, the walking task and the benchmarks share."""
from __future__ import annotations


#: the recommended network's starter spike time (ms): ``analysis.orbit_start`` of it at 250 Hz
RECOMMENDED_T_START = 7.9
#: the recommended network's tonic input onto every PFN neuron (pA, scaled by its rheobase: ``CPGConfig.w_tonic_pfn``)
RECOMMENDED_W_TONIC_PFN = 100.0


def drawn():
    """ReSuMe from the network builder's drawn weights, the paper's way, with the settings the lever study found
    best for it (benchmarks/README.md, lever table), on the authors' starter time: what :func:`recommended` was
    before the constructed start, kept by this name. Its learned patterns hold only at the rate they were
    trained at, and from the NPG's fifth cycle on."""
    from ..cpg.builder import CPGConfig
    from .resume import ReSuMe
    from .config import TrainConfig

    cfg = CPGConfig(pfn_size=1000, w_drive=(200.0, 1100.0))
    rule = ReSuMe(a_when="count_wrong", tau_d=8.0, tau_l=8.0, pre_time="emission")
    return cfg, TrainConfig(rule=rule, optimizer="sgd", learning_rate=1.0, motor_state="carry", epochs=300,
                            skip_cycles=5, train_cycles=3, neuron_freeze=6, hold_ms=1.5, margin_mv=0.2,
                            aim_gap_ms=3.0, end_guard_ms=1.0)


def recommended():
    """The network and training settings cpgjax recommends: :func:`drawn`'s, with three changes that make a
    pattern hold at every tonic rate from 200 to 500 Hz and from the first cycle on (the speed study in
    benchmarks/README.md). The starter spike at ``RECOMMENDED_T_START``, where the NPG enters its periodic
    orbit in cycle 1 at 250 Hz (cycle 1 within 0.6 ms of it, then exact) instead of cycle 5 from the authors'
    5.0 ms (:func:`cpgjax.cpg.analysis.orbit_start`); the tonic input reaching the PFN (``w_tonic_pfn``), so
    that PFN latencies shrink with the period; and each target starting at a constructed readout
    (``TrainConfig(start="constructed")``: one strong synapse per desired spike, on a PFN neuron whose timing
    holds across 200-600 Hz), which the rule then tunes where it is not yet right. (2000 PFN neurons per phase
    aim more spikes within 1 ms but hold fewer patterns at 500 Hz: the speed study's lever table.) Without
    ReSuMe's threshold margin (``margin_mv`` 0): from the constructed start the margin's second simulation per
    epoch changed no figure of the speed study and doubled the epoch's cost."""
    cfg, tc = drawn()
    return (cfg.replace(t_start=RECOMMENDED_T_START, w_tonic_pfn=RECOMMENDED_W_TONIC_PFN),
            tc.replace(start="constructed", margin_mv=0.0))


#: the presets by name (``--preset`` of the command line and the benchmarks)
PRESETS = {"recommended": recommended, "drawn": drawn}


#: judged cycles: after the NPG's start-up (from the authors' starter time, cycles 0-4 differ in phase timing by up
#: to 7 ms and the regular drive locks the network into its periodic orbit from cycle 5 on; from the recommended
#: starter time, from cycle 1 on); training uses cycles 5-7. Cycles 1-5 are reported apart.
JUDGED = range(6, 10)
