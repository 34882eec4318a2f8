"""The figures the documentation quotes, each tied to the results file and key it comes from.

    python benchmarks/claims.py     # checks every claim; exit 1 naming each figure that does not match

Each claim is ``(document, text, results file, values)``: ``text`` holds ``{}`` fields, filled with the
``values`` (functions of the loaded results file, with their format); the filled text must appear in the
document verbatim. So a figure in the text that is not what its results file says fails, and so does a
results file rerun with other figures until the text follows. ``tests/test_claims.py`` runs this.
"""
from __future__ import annotations

import json
import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
RESULTS = os.path.join(ROOT, "benchmarks", "results")


def json_get(root, name):
    """Another results file, loaded (for a claim that compares two)."""
    with open(os.path.join(root, name)) as f:
        return json.load(f)


def _tol(d, n, mode, sigma):
    """One cell of the walk_tolerance table: the draws that rise with the rate, and those straight at every rate."""
    r = d["codes"][n][mode][f"sigma_{sigma:g}"]
    k = len(r["rises"])
    straight = sum(all(abs(x) < 15 for x in row) for row in r["heading_drift_deg"])
    return f"{sum(r['rises'])}/{k} rise, {straight}/{k} straight"


def _tol_ratios(d, n, code_only=False):
    """(least, largest) forward over the replay in a walk_tolerance file's code ``n``: over the code itself
    (``code_only``, which must rise with the rate) or over every draw of every row."""
    c = d["codes"][n]
    rows = [c["sigma_0"]] + ([] if code_only else [c[m][k] for m in d["modes"] for k in c[m]])
    if code_only and not all(c["sigma_0"]["rises"]):
        raise ValueError("the code itself does not rise with the rate")
    r = [f / p for row in rows for draw in row["forward_cm_20s"] for f, p in zip(draw, c["replay_forward_cm_20s"])]
    return min(r), max(r)


def _tol_edge(d, n="25"):
    """(the largest sigma at which every draw of both modes rises with the rate, the smallest at which none
    does) in a walk_tolerance file."""
    c = d["codes"][n]
    rise = {s: [r for m in d["modes"] for r in c[m][f"sigma_{s:g}"]["rises"]] for s in d["sigmas_ms"] if s}
    return max(s for s, r in rise.items() if all(r)), min(s for s, r in rise.items() if not any(r))


def _lever_cells():
    """The speed lever table's cells of one speed_modulation file: per rate 200-600 Hz the patterns surviving and
    (in brackets) the neurons keeping their count; then the share learned and the mean shift at 250 Hz."""
    cells = [(lambda d, r=r: "%.0f%% (%.1f%%)" % (100 * d[f"share_pattern_survives_{r}hz"],
                                                   100 * d["rates"][str(r)]["neurons_same_count_worst_cycle"]), "s")
             for r in (200, 300, 400, 500, 600)]
    return cells + [(lambda d: 100 * d["accuracy_at_base_rate"]["share_learned"], ".0f%"),
                    (lambda d: d["accuracy_at_base_rate"]["mean_shift_ms"], ".2f")]


def _lever64_cells():
    """The cells of one row of the paper's experiment's lever table (a random_targets.py file): learned, neurons
    right, mean shift (median), within 1 ms, learned in cycles 1-3 / 1-9, epochs, time, memory."""
    m = lambda d, k: d["memory"][k] / 1e6  # noqa: E731
    return [(lambda d: 100 * d["share_learned"], ".1f%"), (lambda d: 100 * d["share_neurons_right"], ".2f%"),
            (lambda d: d["mean_shift_ms"], ".2f"), (lambda d: d["median_shift_ms"], ".2f"),
            (lambda d: 100 * d["share_spikes_within_1ms"], ".1f%"),
            (lambda d: 100 * d["share_learned_cycles_1_3"], ".0f%"),
            (lambda d: 100 * d["share_learned_cycles_1_9"], ".0f%"), (lambda d: d["epochs_run"], "d"),
            (lambda d: d["upstream_s"], ".0f"), (lambda d: d["train_s"], ".0f"), (lambda d: d["eval_s"], ".0f"),
            (lambda d: m(d, "argument_bytes_per_target"), ".2f"), (lambda d: m(d, "temp_bytes_per_target"), ".2f")]


#: the rows of that table: results file suffix, the row's label
LEVERS_64 = [("base", "the recommended settings (`random_targets_lever_base.json`)"),
             ("rw06", "construction residual weight 0.6 (`..._rw06.json`)"),
             ("rw05", "construction residual weight 0.5 (`..._rw05.json`)"),
             ("pfn2000", "2000 PFN neurons per phase (`..._pfn2000.json`)"),
             ("tau4", "the rule's tau 4 ms instead of 8 (`..._tau4.json`)"),
             ("hold_off", "no hold (`..._hold_off.json`)"),
             ("aim_off", "no aim (`..._aim_off.json`)"),
             ("margin02", "threshold margin 0.2 mV (`..._margin02.json`)"),
             ("tol05", "tolerance and hold 0.5 ms: the rule tunes on (`..._tol05.json`)"),
             ("tol05_lr10", "the same at learning rate 10 (`..._tol05_lr10.json`)"),
             ("adam10", "the same with adam, lr 10: per-weight adaptive steps (`..._adam10.json`)")]


def _profile(d, settings, B):
    """The case of an epoch_profile.json for one settings and batch size."""
    return next(c for c in d["cases"] if c["settings"] == settings and c["B"] == B)


def _sweep_drift_max(d):
    return max(abs(r["heading_drift_deg"]) for r in d["cpg_rate_sweep"])


def _pc(d, name):
    """The perfect code through one decoding in walk_gap.json: (largest |drift|, least and most forward / replay)."""
    v = d["decoders_across_rates"].values()
    f = [r[name]["forward_cm"] / r["replay"]["forward_cm"] for r in v]
    return max(abs(r[name]["heading_drift_deg"]) for r in v), min(f), max(f)


def _turning(d):
    """The |heading drift| of the sweep's rates that turn (>= 15 deg): (least, most)."""
    t = [abs(r["heading_drift_deg"]) for r in d["cpg_rate_sweep"] if abs(r["heading_drift_deg"]) >= 15]
    return min(t), max(t)


def _fwd_ratios(d, v) -> list:
    """Forward distance over the replay's, every rate of every network of a walk_symmetry variant."""
    return [x for run in d["variants"][v]["runs"].values() for x in _fwd_over_replay(run)]


def _slowdown_600(d, v="mirrored_pfn2500") -> list:
    """How much slower (%) each network of a walk_symmetry variant walks at 600 Hz than at 550 Hz."""
    out = []
    for run in d["variants"][v]["runs"].values():
        f = {r["rate_hz"]: r["forward_cm_20s"] for r in run["cpg_rate_sweep"]}
        out.append(100 * (1 - f[600.0] / f[550.0]))
    return out


def _fwd_over_replay(d):
    return [r["forward_cm_20s"] / r["replay_forward_cm_20s"] for r in d["cpg_rate_sweep"]]


def _all_speed_floors(d) -> bool:
    """Every speed floor of a gait.py sweep met (no fall, straight, >= 0.8x the replay, rising)."""
    return all(v for k, v in d["speed_floors"].items() if k != "rates_failing_drift")


def _steps(d) -> list:
    """Each forward distance of a sweep over the one before."""
    f = [r["forward_cm_20s"] for r in d["cpg_rate_sweep"]]
    return [b / a for a, b in zip(f, f[1:])]


def _sweep_rmse(d, lo, hi) -> list:
    return [r["decoded_rmse_deg"] for r in d["cpg_rate_sweep"] if lo <= r["rate_hz"] <= hi]


def _gain_needed(d) -> float:
    """The CPG's 250 -> 500 Hz gain that 90% of the replay's asks (gait.json's floor)."""
    return 1 + 0.9 * (d["replay_speed_ratio_same_periods"] - 1)


def _code_walk(d, rate: int) -> float:
    """The perfect code's forward cm in 20 s at ``rate`` (Hz) in a walk_tolerance results file (zero-offset row)."""
    return list(d["codes"].values())[0]["sigma_0"]["forward_cm_20s"][0][d["rates_hz"].index(rate)]


def _code_gain(d) -> float:
    """The perfect code's gain from 250 to 500 Hz in a walk_tolerance results file (its zero-offset row)."""
    return _code_walk(d, 500) / _code_walk(d, 250)


def _gain_of(d, v, seed) -> float:
    """One network's gain from 250 to 500 Hz in a walk_symmetry results file."""
    sw = {r["rate_hz"]: r["forward_cm_20s"] for r in d["variants"][v]["runs"][seed]["cpg_rate_sweep"]}
    return sw[500.0] / sw[250.0]


def _sweep_row(r) -> str:
    return (f"| {r['rate_hz']:.0f} Hz | {r['cpg_period_s']:.3f} s | {r['forward_cm_20s']:.1f} cm "
            f"({r['forward_cm_20s'] / r['replay_forward_cm_20s']:.2f}x) | {r['heading_drift_deg']:+.1f} deg | "
            f"{'yes' if r['fell'] else 'no'} | {r['decoded_rmse_deg']:.1f} deg | {r['replay_forward_cm_20s']:.1f} cm, "
            f"{r['replay_heading_drift_deg']:+.1f} deg |")


def _after_cut(d, key):
    return [d[key]["after_cut"][r] for r in ("250.0", "400.0", "500.0")]


def _generator_driven(d):
    return [c for c in d["cases"] if "Poisson" not in c.get("input", "")]


def _random(d):
    return [c for c in d["cases"] if c["case"].startswith("random")]


def _generator_only(d):
    return {"cases": _generator_driven(d)}


#: (document, text with {} fields, results file, [(value of the results, format), ...])
CLAIMS = [
    ("benchmarks/README.md", "| patterns surviving, per-phase normalisation | - | {} | 100% | {} | {} | {} | {} |", "speed_modulation_drawn.json",
     [(lambda d, r=r: 100 * d[f"share_pattern_survives_{r}hz_per_phase"], ".0f%") for r in (200, 300, 400, 500, 600)]),
    ("benchmarks/README.md", "| neurons with the 250 Hz count (worst cycle) | - | {} | 100% | {} | {} | {} | {} |", "speed_modulation_drawn.json",
     [(lambda d, r=r: 100 * d["rates"][str(r)]["neurons_same_count_worst_cycle"], ".0f%") for r in (200, 300, 400, 500, 600)]),
    ("benchmarks/README.md", "or on the CPG: {} of {} spikes.", "scaling.json",
     [(lambda d: sum(c["spikes_differing_f64"] for c in _generator_driven(d)), "d"),
      (lambda d: sum(c["nest_spikes"] for c in _generator_driven(d)), ",d")]),
    ("benchmarks/README.md", "cpgjax float32 is {}-{}x NEST with 2 threads (medians over the rounds) on the random networks and\n  {}x on the CPG. The lowest round is {}x", "scaling.json",
     [(lambda d: min(c["ratio_vs_nest_2threads"] for c in _random(d)), ".2f"),
      (lambda d: max(c["ratio_vs_nest_2threads"] for c in _random(d)), ".2f"),
      (lambda d: d["cases"][-1]["ratio_vs_nest_2threads"], ".2f"),
      (lambda d: min(min(c["ratio_vs_nest_2threads_per_round"]) for c in d["cases"]), ".2f")]),
    ("benchmarks/README.md", "- Float64 is {}-{}x NEST with 2 threads.", "scaling.json",
     [(lambda d: min(c["ratio_f64_vs_nest_2threads"] for c in d["cases"]), ".2f"),
      (lambda d: max(c["ratio_f64_vs_nest_2threads"] for c in d["cases"]), ".2f")]),
    ("README.md", "and on the {} generator-driven random\n  networks and the CPG of `scaling.json` (up to {} neurons and {} M synapses; {} of {} spikes\n  differ)", "scaling.json",
     [(lambda d: len(_random(_generator_only(d))), "d"), (lambda d: max(c["neurons"] for c in d["cases"]), ",d"),
      (lambda d: max(c["synapses"] for c in d["cases"]) / 1e6, ".0f"),
      (lambda d: sum(c["spikes_differing_f64"] for c in _generator_driven(d)), "d"),
      (lambda d: sum(c["nest_spikes"] for c in _generator_driven(d)), ",d")]),
    ("README.md", "On random networks the ratio is\n  {}-{}x (medians over the rounds; the lowest round {}x; `scaling.json`).", "scaling.json",
     [(lambda d: min(c["ratio_vs_nest_2threads"] for c in _random(d)), ".2f"),
      (lambda d: max(c["ratio_vs_nest_2threads"] for c in _random(d)), ".2f"),
      (lambda d: min(min(c["ratio_vs_nest_2threads_per_round"]) for c in _random(d)), ".2f")]),
    ("README.md", "({} neurons, {} M synapses, {} s) runs in {}-{} s in\n  float32", "simulate.json",
     [(lambda d: d["neurons"], "d"), (lambda d: d["synapses"] / 1e6, ".2f"), (lambda d: d["t_sim_ms"] / 1000, ".0f"),
      (lambda d: min(d["cpgjax_f32_runs_s"]), ".2f"), (lambda d: max(d["cpgjax_f32_runs_s"]), ".2f")]),
    ("README.md", "{}-{}x faster than NEST with 2 threads per interleaved round (ratio of the medians {}x),\n  with the same count of {} spikes",
     "simulate.json", [(lambda d: min(d["ratio_vs_nest_2threads_per_round"]), ".2f"),
                       (lambda d: max(d["ratio_vs_nest_2threads_per_round"]), ".2f"),
                       (lambda d: d["ratio_vs_nest_2threads"], ".2f"),
                       (lambda d: d["nest_spikes"] == d["cpgjax_spikes_f32"] == d["cpgjax_spikes_f64"] and d["nest_spikes"], ",")]),
    ("benchmarks/README.md", "Speed ratio fast / nominal: **{}**", "gait.json",
     [(lambda d: d["speed_ratio_fast_over_nominal"], ".2f")]),
    ("benchmarks/README.md", "would be {}.", "gait.json",
     [(lambda d: d["walk_period_sweep"]["1.0"]["forward_cm_20s"] / d["walk_period_sweep"]["2.0"]["forward_cm_20s"], ".2f")]),
    ("benchmarks/README.md", "float64 gives NEST's trains exactly ({} spikes differ by neuron and step)", "simulate.json",
     [(lambda d: d["spikes_differing_f64"], "d")]),
    ("benchmarks/README.md", "**{} of {} pulses** are off by more than 1 deg", "deploy.json",
     [(lambda d: d["learned_cpg_firmware_simavr"]["pulses_over_1deg"], "d"),
      (lambda d: d["learned_cpg_firmware_simavr"]["pulses_compared"], "d")]),
    ("benchmarks/README.md", "max |error| **{} deg**", "deploy.json",
     [(lambda d: d["firmware_simavr"]["pulse_error_deg_max_abs"], ".2f")]),
    ("README.md", "{} random targets trained at once and judged in the full network: {} learned", "random_targets.json",
     [(lambda d: d["n_targets"], "d"), (lambda d: 100 * d["share_learned"], ".1f%")]),
    ("README.md", "mean spike shift {} ms (the paper: about 2.1 ms), every target right from the first\n  cycle after the start",
     "random_targets.json",
     [(lambda d: d["share_learned_cycles_1_9"] == 1.0 and d["train_config"]["start"] == "constructed"
       and d["mean_shift_ms"], ".2f")]),
    ("README.md", "the paper's way (`--preset drawn`): {} learned, {} ms (`random_targets_drawn.json`)",
     "random_targets_drawn.json",
     [(lambda d: 100 * d["share_learned"], ".1f%"), (lambda d: d["mean_shift_ms"], ".2f")]),
    ("README.md", "for 256 targets, every fixed cost included, is {}-{}x faster per round", "vs_nest_recommended.json",
     [(lambda d: d["end_to_end_b256"]["ratio_range"][0], ".0f"), (lambda d: d["end_to_end_b256"]["ratio_range"][1], ".0f")]),
    ("README.md", "with ReSuMe's best settings, and {}-{}x with\n  the paper's plain rule", "vs_nest.json",
     [(lambda d: d["end_to_end_b256"]["ratio_range"][0], ".0f"), (lambda d: d["end_to_end_b256"]["ratio_range"][1], ".0f")]),
    ("benchmarks/README.md", "Floors: end to end >= 100x at B = 256 for both: met (plain {}-{}x", "vs_nest.json",
     [(lambda d: d["end_to_end_b256"]["ratio_range"][0], ".0f"), (lambda d: d["end_to_end_b256"]["ratio_range"][1], ".0f")]),
    ("benchmarks/README.md", "**The plain rule\nmeets it** ({}x [{}, {}] at B = 256, {}x [{}, {}] at B = 1024", "epoch_profile.json",
     [(lambda d, B=B, i=i: (_profile(d, "plain", B)["over_bare"], *_profile(d, "plain", B)["over_bare_range"])[i], ".2f")
      for B in (256, 1024) for i in range(3)]),
    ("benchmarks/README.md", "**the recommended settings\nmeet it** ({}x [{}, {}] at B = 256, {}x [{}, {}] at B = 1024; {}x and {}x at ea53bb1,\n"
     "when {} of 5 rounds at each size were above 2x)",
     "epoch_profile.json",
     [(lambda d, B=B, i=i: (_profile(d, "recommended", B)["over_bare"], *_profile(d, "recommended", B)["over_bare_range"])[i],
       ".2f") for B in (256, 1024) for i in range(3)]
     + [(lambda d, B=B: max(r["ratio"] for r in _profile(d, "recommended", B)["rounds"]) < 2
         and _profile(json_get(RESULTS, "epoch_profile_ea53bb1.json"), "recommended", B)["over_bare"], ".2f") for B in (256, 1024)]
     + [(lambda d: len({sum(r["ratio"] > 2 for r in _profile(json_get(RESULTS, "epoch_profile_ea53bb1.json"), "recommended", B)["rounds"])
                        for B in (256, 1024)}) == 1
         and sum(r["ratio"] > 2 for r in _profile(json_get(RESULTS, "epoch_profile_ea53bb1.json"), "recommended", 256)["rounds"]), "d")]),
    ("benchmarks/README.md", "ReSuMe from drawn weights\nwith the threshold margin does not ({}x [{}, {}] and {}x [{}, {}];",
     "epoch_profile.json",
     [(lambda d, B=B, i=i: (_profile(d, "drawn", B)["over_bare"], *_profile(d, "drawn", B)["over_bare_range"])[i], ".2f")
      for B in (256, 1024) for i in range(3)]),
    ("README.md", "A training epoch costs {}x a bare\n  simulation of the same motor neurons with the plain rule, {}x with the recommended settings (median\n"
     "  over rounds; the worst round {}x: the rule works on each neuron's few constructed synapses alone), {}-{}x\n  with",
     "epoch_profile.json",
     [(lambda d: max(_profile(d, "plain", B)["over_bare"] for B in (256, 1024)), ".1f"),
      (lambda d: max(_profile(d, "recommended", B)["over_bare"] for B in (256, 1024)), ".1f"),
      (lambda d: max(_profile(d, "recommended", B)["over_bare_range"][1] for B in (256, 1024)), ".1f"),
      (lambda d: min(_profile(d, "drawn", B)["over_bare"] for B in (256, 1024)), ".1f"),
      (lambda d: max(_profile(d, "drawn", B)["over_bare"] for B in (256, 1024)), ".1f")]),
    ("benchmarks/README.md", "**{}% learned**, mean shift **{} ms**,\n{}% of spikes within 1 ms", "random_targets_c0856a2.json",
     [(lambda d: 100 * d["share_learned"], ".1f"), (lambda d: d["mean_shift_ms"], ".2f"),
      (lambda d: 100 * d["share_spikes_within_1ms"], ".1f")]),
    ("benchmarks/README.md", "time **{} s**: upstream {} s, training {} s", "random_targets_c0856a2.json",
     [(lambda d: d["wall_s"], ".0f"), (lambda d: d["upstream_s"], ".0f"), (lambda d: d["train_s"], ".0f")]),
    ("benchmarks/README.md", "| eb37679 (before) | {} s | {} / {} / {} s | {} | {} ms | {} |", "end_to_end.json",
     [(lambda d: d["rounds"][0]["old"]["process_wall_s"], ".0f"), (lambda d: d["rounds"][0]["old"]["upstream_s"], ".0f"),
      (lambda d: d["rounds"][0]["old"]["train_s"], ".0f"), (lambda d: d["rounds"][0]["old"]["eval_s"], ".0f"),
      (lambda d: 100 * d["rounds"][0]["old"]["share_learned"], ".1f%"), (lambda d: d["rounds"][0]["old"]["mean_shift_ms"], ".2f"),
      (lambda d: 100 * d["rounds"][0]["old"]["share_spikes_within_1ms"], ".1f%")]),
    ("benchmarks/README.md", "| {} | {} s | {} / {} / {} s | {} | {} ms | {} |", "end_to_end.json",
     [(lambda d: d["new_commit"], "s"), (lambda d: d["rounds"][0]["new"]["process_wall_s"], ".0f"),
      (lambda d: d["rounds"][0]["new"]["upstream_s"], ".0f"),
      (lambda d: d["rounds"][0]["new"]["train_s"], ".0f"), (lambda d: d["rounds"][0]["new"]["eval_s"], ".0f"),
      (lambda d: 100 * d["rounds"][0]["new"]["share_learned"], ".1f%"), (lambda d: d["rounds"][0]["new"]["mean_shift_ms"], ".2f"),
      (lambda d: 100 * d["rounds"][0]["new"]["share_spikes_within_1ms"], ".1f%")]),
    ("benchmarks/README.md", "**{}x faster end to end** (one round each", "end_to_end.json",
     [(lambda d: len(d["rounds"]) == 1 and d["speedup_median"], ".2f")]),
    ("README.md", "The whole job, judging\n  included, takes {} s on 2 cores, {}x faster than with the trainer before ({}, run after it on the\n"
     "  same machine: {} s; `end_to_end.json`)", "end_to_end.json",
     [(lambda d: d["rounds"][0]["new"]["process_wall_s"], ".0f"), (lambda d: d["speedup_median"], ".2f"),
      (lambda d: d["old_commit"], "s"), (lambda d: d["rounds"][0]["old"]["process_wall_s"], ".0f")]),
    ("benchmarks/README.md", "; {}x before)", "epoch_profile_before.json",
     [(lambda d: _profile(d, "plain", 256)["over_bare"], ".2f")]),
    ("README.md", "runs at {}-{}x real time with 150 PFN neurons per phase\n  and at {}-{}x with 500, per run", "deploy.json",
     [(lambda d: min(d["live_cpg"]["150"]["rtf_per_run"]), ".1f"), (lambda d: max(d["live_cpg"]["150"]["rtf_per_run"]), ".1f"),
      (lambda d: min(d["live_cpg"]["500"]["rtf_per_run"]), ".2f"), (lambda d: max(d["live_cpg"]["500"]["rtf_per_run"]), ".2f")]),
    ("README.md", "every one of {} random patterns holds at\n  200, 300, 400 and 500 Hz", "speed_modulation.json",
     [(lambda d: all(d[f"share_pattern_survives_{r}hz"] == 1.0 for r in (200, 300, 400, 500))
       and all(d["rates"][str(r)]["neurons_same_count_worst_cycle"] >= 0.95 for r in (200, 300, 400, 500))
       and d["accuracy_at_base_rate"]["share_learned"] == 1.0 and d["n_targets"], "d")]),
    ("README.md", "none holds at 600 Hz yet. Learned from drawn weights, none holds at any other rate",
     "speed_modulation_drawn.json",
     [(lambda d: (all(d[f"share_pattern_survives_{r}hz"] == 0.0 for r in (200, 300, 400, 500, 600))
                  and json_get(RESULTS, "speed_modulation.json")["share_pattern_survives_600hz"] == 0.0) or None, "")]),
    ("README.md", "makes {}% of {} targets right in cycles 1-3 (`random_targets_16_drawn_t79.json`; {}% before)",
     "random_targets_16_drawn_t79.json",
     [(lambda d: 100 * d["share_learned_cycles_1_3"], ".1f"), (lambda d: d["n_targets"], "d"),
      (lambda d: 100 * json_get(RESULTS, "random_targets_16.json")["share_learned_cycles_1_3"], ".2f")]),
    ("README.md", "and {}% of the spikes within 1 ms (the\nchoice trades aim", "random_targets.json",
     [(lambda d: 100 * d["share_spikes_within_1ms"], ".0f")]),
    ("README.md", "turns by up\nto {} deg in 20 s at rates it was not trained at", "gait_speed.json",
     [(_sweep_drift_max, ".0f")]),
    ("benchmarks/README.md", "| targets learned, cycles 6-9 | **{}** | {} | >= 95% |", "random_targets.json",
     [(lambda d: 100 * d["share_learned"], ".1f%"),
      (lambda d: 100 * json_get(RESULTS, "random_targets_drawn.json")["share_learned"], ".1f%")]),
    ("benchmarks/README.md", "| mean spike shift (median) | **{} ms** ({}) | {} ms ({}) | <= 2.1 ms |", "random_targets.json",
     [(lambda d: d["mean_shift_ms"], ".2f"), (lambda d: d["median_shift_ms"], ".2f"),
      (lambda d: json_get(RESULTS, "random_targets_drawn.json")["mean_shift_ms"], ".2f"),
      (lambda d: json_get(RESULTS, "random_targets_drawn.json")["median_shift_ms"], ".2f")]),
    ("benchmarks/README.md", "| desired spikes within 1 ms | {} | {} | |", "random_targets.json",
     [(lambda d: 100 * d["share_spikes_within_1ms"], ".1f%"),
      (lambda d: 100 * json_get(RESULTS, "random_targets_drawn.json")["share_spikes_within_1ms"], ".1f%")]),
    ("benchmarks/README.md", "| learned in cycles 1-3 / over cycles 1-9 | **{} / {}** | {} / {} | >= 90% / >= 90% |",
     "random_targets.json",
     [(lambda d: 100 * d["share_learned_cycles_1_3"], ".1f%"), (lambda d: 100 * d["share_learned_cycles_1_9"], ".1f%"),
      (lambda d: 100 * json_get(RESULTS, "random_targets_drawn.json")["share_learned_cycles_1_3"], ".1f%"),
      (lambda d: 100 * json_get(RESULTS, "random_targets_drawn.json")["share_learned_cycles_1_9"], ".1f%")]),
    ("benchmarks/README.md", "| wall time: upstream and construction / training / judging | {} / {} / {} s ({} s) |",
     "random_targets.json",
     [(lambda d: d["upstream_s"], ".0f"), (lambda d: d["train_s"], ".0f"), (lambda d: d["eval_s"], ".0f"),
      (lambda d: d["wall_s"], ".0f")]),
    ("benchmarks/README.md", "Before (`random_targets_tune1400.json`: tuned weights from 1400 pA, margin 0.2 mV): {} learned, mean shift\n"
     "{} ms (median {}), {} of the spikes within 1 ms, the last target stopped at epoch {}, wall time\n{} / {} / {} s ({} s).",
     "random_targets_tune1400.json",
     [(lambda d: 100 * d["share_learned"], ".1f%"), (lambda d: d["mean_shift_ms"], ".2f"),
      (lambda d: d["median_shift_ms"], ".2f"), (lambda d: 100 * d["share_spikes_within_1ms"], ".1f%"),
      (lambda d: d["epochs_run"], "d"), (lambda d: d["upstream_s"], ".0f"), (lambda d: d["train_s"], ".0f"),
      (lambda d: d["eval_s"], ".0f"), (lambda d: d["wall_s"], ".0f")]),
    ("benchmarks/README.md", "instead of 1400 pA (4.0 ms) took the spikes within 1 ms from {} to {} and the mean shift from {} to\n"
     "{} ms, while the chosen neurons' move across rates fell slightly (median {} to {} ms)", "random_targets.json",
     [(lambda d: 100 * json_get(RESULTS, "random_targets_tune1400.json")["share_spikes_within_1ms"], ".1f%"),
      (lambda d: 100 * d["share_spikes_within_1ms"], ".1f%"),
      (lambda d: json_get(RESULTS, "random_targets_tune1400.json")["mean_shift_ms"], ".2f"), (lambda d: d["mean_shift_ms"], ".2f"),
      (lambda d: json_get(RESULTS, "speed_modulation_tune1400.json")["construction"]["residual_of_chosen"]["median_ms"], ".2f"),
      (lambda d: json_get(RESULTS, "speed_modulation.json")["construction"]["residual_of_chosen"]["median_ms"], ".2f")]),
    ("benchmarks/README.md", "| recommended: patterns surviving (whole cycle / each phase apart) | {} / {} | {} / {} | {} / {} | {} / {} | {} / {} |",
     "speed_modulation.json",
     [(lambda d, r=r, k=k: 100 * d[f"share_pattern_survives_{r}hz{k}"], ".0f%")
      for r in (200, 300, 400, 500, 600) for k in ("", "_per_phase")]),
    ("benchmarks/README.md", "| recommended: neurons with the 250 Hz count, worst cycle | {} | {} | {} | {} | {} |",
     "speed_modulation.json",
     [(lambda d, r=r: 100 * d["rates"][str(r)]["neurons_same_count_worst_cycle"], ".1f%" if r < 500 else ".2f%")
      for r in (200, 300, 400, 500, 600)]),
    ("benchmarks/README.md", "| recommended: patterns within 3 ms of the desired one (time-normalised) | {} | {} | {} | {} | {} |",
     "speed_modulation.json",
     [(lambda d, r=r: 100 * d["rates"][str(r)]["share_survives_vs_desired"], ".0f%") for r in (200, 300, 400, 500, 600)]),
    ("benchmarks/README.md", "| ReSuMe from drawn weights: patterns surviving | {} | {} | {} | {} | {} |",
     "speed_modulation_drawn.json",
     [(lambda d, r=r: 100 * d[f"share_pattern_survives_{r}hz"], ".0f%") for r in (200, 300, 400, 500, 600)]),
    ("benchmarks/README.md", "| ReSuMe from drawn weights: neurons with the 250 Hz count | {} | {} | {} | {} | {} |",
     "speed_modulation_drawn.json",
     [(lambda d, r=r: 100 * d["rates"][str(r)]["neurons_same_count_worst_cycle"], ".0f%") for r in (200, 300, 400, 500, 600)]),
    ("benchmarks/README.md", "At 250 Hz all {} are learned (mean shift {} ms)", "speed_modulation.json",
     [(lambda d: d["accuracy_at_base_rate"]["share_learned"] == 1.0 and d["n_targets"], "d"),
      (lambda d: d["accuracy_at_base_rate"]["mean_shift_ms"], ".2f")]),
    ("benchmarks/README.md", "| the same, starter at 7.9 ms (`random_targets_16_drawn_t79.json`) | {} | {} | {} |",
     "random_targets_16_drawn_t79.json",
     [(lambda d: d["cpg_config"]["t_start"] == 7.9 and 100 * d["share_learned"], ".1f%"),
      (lambda d: 100 * d["share_learned_cycles_1_3"], ".1f%"), (lambda d: 100 * d["share_learned_cycles_1_9"], ".1f%")]),
    ("benchmarks/README.md", "| ReSuMe from drawn weights, starter at 5.0 ms (`random_targets_16.json`) | {} | {} | {} |",
     "random_targets_16.json",
     [(lambda d: 100 * d["share_learned"], ".1f%"), (lambda d: 100 * d["share_learned_cycles_1_3"], ".2f%"),
      (lambda d: 100 * d["share_learned_cycles_1_9"], ".0f%")]),
    ("benchmarks/README.md", "(0.{}% missed in cycles\n1-5 against 0.{}% in cycles 6-9)", "random_targets_16_drawn_t79.json",
     [(lambda d: round(1e4 * d["startup_cycles_1_5"]["missed_rate"]), "02d"), (lambda d: round(1e4 * d["missed_rate"]), "02d")]),
    ("benchmarks/README.md", "| recommended (`speed_modulation.json`) | {} | {} | {} | {} | {} | {}, {} ms |", "speed_modulation.json", _lever_cells()),
    ("benchmarks/README.md", "| with the threshold margin, 0.2 mV (`speed_modulation_margin02.json`) | {} | {} | {} | {} | {} | {}, {} ms |", "speed_modulation_margin02.json", _lever_cells()),
    ("benchmarks/README.md", "| tuned weights from 1400 pA, margin 0.2 mV: the recommended settings before (`speed_modulation_tune1400.json`) | {} | {} | {} | {} | {} | {}, {} ms |", "speed_modulation_tune1400.json", _lever_cells()),
    ("benchmarks/README.md", "| 2000 PFN neurons per phase (`speed_modulation_pfn2000.json`, made at 5f6a6e8 with the preset so) | {} | {} | {} | {} | {} | {}, {} ms |", "speed_modulation_pfn2000.json", _lever_cells()),
    ("benchmarks/README.md", "| residual weight 0.5 (`speed_modulation_rw05.json`) | {} | {} | {} | {} | {} | {}, {} ms |", "speed_modulation_rw05.json", _lever_cells()),
    ("benchmarks/README.md", "| residual weight 0.6 (`speed_modulation_rw06.json`) | {} | {} | {} | {} | {} | {}, {} ms |", "speed_modulation_rw06.json", _lever_cells()),
    ("benchmarks/README.md", "aim {} of the desired spikes within 1 ms (the construction's record in `random_targets.json`: median aim\n"
     "  error {} ms, p90 {} ms), and {} land there", "random_targets.json",
     [(lambda d: 100 * d["construction"]["aim_error"]["share_within_1ms"], ".1f%"),
      (lambda d: d["construction"]["aim_error"]["median_ms"], ".2f"), (lambda d: d["construction"]["aim_error"]["p90_ms"], ".2f"),
      (lambda d: 100 * d["share_spikes_within_1ms"], ".1f%")]),
    *[("benchmarks/README.md", f"| {label} | {{}} | {{}} | {{}} ms ({{}}) | {{}} | {{}} / {{}} | {{}} | {{}} / {{}} / {{}} s | {{}} + {{}} |",
       f"random_targets_lever_{name}.json", _lever64_cells()) for name, label in LEVERS_64],
    ("benchmarks/README.md", "| calibrated at 200-500 Hz only (`speed_modulation_hz200_500.json`) | {} | {} | {} | {} | {} | {}, {} ms |", "speed_modulation_hz200_500.json", _lever_cells()),
    ("benchmarks/README.md", "| ReSuMe from drawn weights (`speed_modulation_drawn.json`) | {} | {} | {} | {} | {} | {}, {} ms |", "speed_modulation_drawn.json", _lever_cells()),
    ("benchmarks/README.md", "(median {} ms against {} ms over\n200-600 Hz)", "speed_modulation_hz200_500.json",
     [(lambda d: d["construction"]["residual_of_chosen"]["median_ms"], ".2f"),
      (lambda d: json_get(RESULTS, "speed_modulation_tune1400.json")["construction"]["residual_of_chosen"]["median_ms"], ".2f")]),
    ("benchmarks/README.md", "yet {} of 16 patterns fail at 500 Hz", "speed_modulation_hz200_500.json",
     [(lambda d: round(16 * (1 - d["share_pattern_survives_500hz"])), "d")]),
    ("benchmarks/README.md", "| 1-3 | {} | {} ms | {} | {} / {} | 100% |", "random_targets_density16.json",
     [(lambda d: 100 * d["density"]["1-3"]["share_learned"], ".0f%"), (lambda d: d["density"]["1-3"]["mean_shift_ms"], ".2f"),
      (lambda d: 100 * d["density"]["1-3"]["share_spikes_within_1ms"], ".1f%"),
      (lambda d: 100 * d["density"]["1-3"]["share_learned_cycles_1_3"], ".0f%"),
      (lambda d: d["density"]["1-3"]["share_neurons_right"] == 1.0 and 100 * d["density"]["1-3"]["share_learned_cycles_1_9"], ".0f%")]),
    ("benchmarks/README.md", "| 5 | {} | {} ms | {} | {} / {} | 94% |", "random_targets_density16.json",
     [(lambda d: 100 * d["density"]["5-5"]["share_learned"], ".0f%"), (lambda d: d["density"]["5-5"]["mean_shift_ms"], ".2f"),
      (lambda d: 100 * d["density"]["5-5"]["share_spikes_within_1ms"], ".1f%"),
      (lambda d: 100 * d["density"]["5-5"]["share_learned_cycles_1_3"], ".0f%"),
      (lambda d: d["density"]["5-5"]["share_neurons_right"] == 1.0 and 100 * d["density"]["5-5"]["share_learned_cycles_1_9"], ".0f%")]),
    ("benchmarks/README.md", "| 10 | {} | {} ms | {} | {} / {} | 63% |", "random_targets_density16.json",
     [(lambda d: 100 * d["density"]["10-10"]["share_learned"], ".0f%"), (lambda d: d["density"]["10-10"]["mean_shift_ms"], ".2f"),
      (lambda d: 100 * d["density"]["10-10"]["share_spikes_within_1ms"], ".1f%"),
      (lambda d: 100 * d["density"]["10-10"]["share_learned_cycles_1_3"], ".0f%"),
      (lambda d: d["density"]["10-10"]["share_neurons_right"] == 1.0 and 100 * d["density"]["10-10"]["share_learned_cycles_1_9"], ".0f%")]),
    ("docs/guide.md", "it falls silent about {} ms after the cut", "self_sustaining.json",
     [(lambda d: d["default"]["after_cut"]["250.0"]["runs_on_ms"], ".0f")]),
    ("docs/guide.md", "keeps its spike counts in {}% of its motor neurons at 300 Hz and {}%\nat 500 Hz ({} random targets",
     "speed_lever_base.json", [(lambda d: 100 * d["rates"]["300"]["neurons_same_count_worst_cycle"], ".0f"),
                               (lambda d: 100 * d["rates"]["500"]["neurons_same_count_worst_cycle"], ".0f"),
                               (lambda d: d["n_targets"], "d")]),
    ("benchmarks/README.md", "straight (|drift| < 15 deg) at every rate but **200 Hz ({} deg)** and through the ramp",
     "gait_speed_constructed.json", [(lambda d: d["speed_floors"]["rates_failing_drift"] == [200.0]
                                      and d["cpg_rate_sweep"][0]["heading_drift_deg"], ".1f")]),
    ("benchmarks/README.md", "keeps it within {} deg at every rate from 200 to 600 Hz, at {}-{}x the replay's distance",
     "walk_gap.json", [(lambda d: max(abs(v["cycle"]["heading_drift_deg"]) for v in d["decoders_across_rates"].values()), ".1f"),
                       (lambda d: min(v["cycle"]["forward_cm"] / v["replay"]["forward_cm"] for v in d["decoders_across_rates"].values()), ".2f"),
                       (lambda d: max(v["cycle"]["forward_cm"] / v["replay"]["forward_cm"] for v in d["decoders_across_rates"].values()), ".2f")]),
    ("benchmarks/README.md", "| 600 Hz | 0.914 s | {} cm | {} deg | no | {} deg | 54.6 cm |",
     "gait_speed_constructed_standing.json",
     [(lambda d: d["cpg_rate_sweep"][-1]["forward_cm_20s"], ".1f"), (lambda d: d["cpg_rate_sweep"][-1]["heading_drift_deg"], "+.1f"),
      (lambda d: d["cpg_rate_sweep"][-1]["decoded_rmse_deg"], ".1f")]),
    ("benchmarks/README.md", "No fall, forward at {}-{}x the replay and rising with the rate at every step; straight at every rate but\n200 Hz and 600 Hz",
     "gait_speed_constructed_standing.json",
     [(lambda d: d["speed_floors"]["no_fall"] and d["speed_floors"]["forward_rises_with_rate"]
       and d["speed_floors"]["rates_failing_drift"] == [200.0, 600.0]
       and min(r["forward_cm_20s"] / r["replay_forward_cm_20s"] for r in d["cpg_rate_sweep"]), ".2f"),
      (lambda d: max(r["forward_cm_20s"] / r["replay_forward_cm_20s"] for r in d["cpg_rate_sweep"]), ".2f")]),
    ("benchmarks/README.md", "| as encoded (20 ms windows) | {} deg | {}-{}x |", "walk_gap.json",
     [(lambda d: _pc(d, "cycle")[0], ".1f"), (lambda d: _pc(d, "cycle")[1], ".2f"), (lambda d: _pc(d, "cycle")[2], ".2f")]),
    ("benchmarks/README.md", "left partner's half a cycle on) | {} deg | {}-{}x |", "walk_gap.json",
     [(lambda d: _pc(d, "cycle_mirrored")[0], ".1f"), (lambda d: _pc(d, "cycle_mirrored")[1], ".2f"),
      (lambda d: _pc(d, "cycle_mirrored")[2], ".2f")]),
    ("benchmarks/README.md", "1448/1440 the code's) | {} deg | {}-{}x |", "walk_gap.json",
     [(lambda d: _pc(d, "cycle_whole_windows")[0], ".1f"), (lambda d: _pc(d, "cycle_whole_windows")[1], ".2f"),
      (lambda d: _pc(d, "cycle_whole_windows")[2], ".2f")]),
    ("benchmarks/README.md", "| whole windows, mirrored | {} deg | {}-{}x |", "walk_gap.json",
     [(lambda d: _pc(d, "cycle_whole_windows_mirrored")[0], ".1f"), (lambda d: _pc(d, "cycle_whole_windows_mirrored")[1], ".2f"),
      (lambda d: _pc(d, "cycle_whole_windows_mirrored")[2], ".2f")]),
    ("benchmarks/README.md", "| the gait replayed | {} deg | 1 |", "walk_gap.json", [(lambda d: _pc(d, "replay")[0], ".1f")]),
    *[("benchmarks/README.md", f"(`{v}`) | {{}}% | {{}} deg | {{}} deg | {{}} of 3 | {{}} of 3 |", "walk_symmetry.json",
       [(lambda d, v=v: 100 * d["variants"][v]["summary"]["share_within_15deg"], ".0f"),
        (lambda d, v=v: d["variants"][v]["summary"]["median_abs_drift_deg"], ".1f"),
        (lambda d, v=v: d["variants"][v]["summary"]["max_abs_drift_deg"], ".1f"),
        (lambda d, v=v: d["variants"][v]["summary"]["networks_straight_everywhere"], "d"),
        (lambda d, v=v: d["variants"][v]["summary"]["networks_meeting_every_floor"], "d")])
      for v in ("cycle", "mirrored", "mirrored_pfn1500", "mirrored_pfn2500")],
    ("benchmarks/README.md", "(`mirrored_pfn2500_window`, below) | {}% | {} deg | {} deg | {} of 3 | {} of 3 |",
     "walk_symmetry_window.json",
     [(lambda d: 100 * d["variants"]["mirrored_pfn2500_window"]["summary"]["share_within_15deg"], ".0f"),
      (lambda d: d["variants"]["mirrored_pfn2500_window"]["summary"]["median_abs_drift_deg"], ".1f"),
      (lambda d: d["variants"]["mirrored_pfn2500_window"]["summary"]["max_abs_drift_deg"], ".1f"),
      (lambda d: d["variants"]["mirrored_pfn2500_window"]["summary"]["networks_straight_everywhere"], "d"),
      (lambda d: d["variants"]["mirrored_pfn2500_window"]["summary"]["networks_meeting_every_floor"], "d")]),
    *[("benchmarks/README.md", f"| `mirrored_pfn2500_window` | {s} | none | {{}} | {{}}-{{}}x | none | {{}} / {{}} deg |",
       "walk_symmetry_window.json",
       [(lambda d, s=s: d["variants"]["mirrored_pfn2500_window"]["runs"][s]["cpg_ramp"]["heading_drift_deg"], "+.1f"),
        (lambda d, s=s: min(_fwd_over_replay(d["variants"]["mirrored_pfn2500_window"]["runs"][s])), ".2f"),
        (lambda d, s=s: max(_fwd_over_replay(d["variants"]["mirrored_pfn2500_window"]["runs"][s])), ".2f"),
        *[(lambda d, s=s, r=r: {x["rate_hz"]: x["decoded_rmse_deg"] for x in
                                d["variants"]["mirrored_pfn2500_window"]["runs"][s]["cpg_rate_sweep"]}[r], ".1f")
          for r in (250.0, 600.0)]])
      for s in ("0", "1", "2")],
    ("benchmarks/README.md", "every walk stays within 15 deg (largest\n{} deg), none falls, each network walks at {}-{}x the replay's distance",
     "walk_symmetry_window.json",
     [(lambda d: d["variants"]["mirrored_pfn2500_window"]["summary"]["share_within_15deg"] == 1.0
       and d["variants"]["mirrored_pfn2500_window"]["summary"]["falls"] == 0
       and d["variants"]["mirrored_pfn2500_window"]["summary"]["max_abs_drift_deg"], ".1f"),
      (lambda d: min(_fwd_ratios(d, "mirrored_pfn2500_window")), ".2f"),
      (lambda d: max(_fwd_ratios(d, "mirrored_pfn2500_window")), ".2f")]),
    ("benchmarks/README.md", "rises with the rate at every step: at 600 Hz {}, {} and {} cm, the fastest of each sweep",
     "walk_symmetry_window.json",
     [(lambda d, s=s: d["variants"]["mirrored_pfn2500_window"]["summary"]["networks_rising"] == 3 and
       max(d["variants"]["mirrored_pfn2500_window"]["runs"][s]["cpg_rate_sweep"], key=lambda x: x["forward_cm_20s"])
       ["forward_cm_20s"] if max(d["variants"]["mirrored_pfn2500_window"]["runs"][s]["cpg_rate_sweep"],
                                 key=lambda x: x["forward_cm_20s"])["rate_hz"] == 600.0 else None, ".1f")
      for s in ("0", "1", "2")]),
    ("benchmarks/README.md", "(`walk_symmetry_window_9c4a927.json`) met them on {} of 3 (network 2 walked {}% slower at 600 Hz than at 550 Hz)",
     "walk_symmetry_window_9c4a927.json",
     [(lambda d: d["variants"]["mirrored_pfn2500_window"]["summary"]["networks_meeting_every_floor"], "d"),
      (lambda d: _slowdown_600(d, "mirrored_pfn2500_window")[2], ".0f")]),
    ("benchmarks/README.md", "and other rates turn: {}% of its walks within\n  15 deg", "walk_symmetry_ecea43c.json",
     [(lambda d: 100 * d["variants"]["mirrored_jitter_0.05"]["summary"]["share_within_15deg"], ".0f")]),
    *[("benchmarks/README.md", f"| {n} per joint | {m} | {{}} | {{}} | {{}} |", f, [(lambda d, n=n, m=m, g=g: _tol(d, n, m, g), "s")
                                                                         for g in (2, 3, 4)])
      for n, f in (("25", "walk_tolerance.json"), ("50", "walk_tolerance_n50.json")) for m in ("fixed", "grow")],
    ("benchmarks/README.md", "the 25-per-joint code walks {}-{}x the replay and rises at every step, the 50-per-joint code\n{}-{}x",
     "walk_tolerance.json",
     [(lambda d: _tol_ratios(d, "25", True)[0], ".2f"), (lambda d: _tol_ratios(d, "25", True)[1], ".2f"),
      (lambda d: _tol_ratios(json_get(RESULTS, "walk_tolerance_n50.json"), "50", True)[0], ".2f"),
      (lambda d: _tol_ratios(json_get(RESULTS, "walk_tolerance_n50.json"), "50", True)[1], ".2f")]),
    ("README.md", "the code tolerates motor spikes off\nby about {} ms, the same every cycle, and fails at {}", "walk_tolerance.json",
     [(lambda d: _tol_edge(d)[0], "g"), (lambda d: _tol_edge(d)[1], "g")]),
    ("benchmarks/README.md", "every draw of every row walks at >= 0.8x the replay at every rate ({}-{}x)", "walk_tolerance.json",
     [(lambda d: min(_tol_ratios(d, "25")[0], _tol_ratios(json_get(RESULTS, "walk_tolerance_n50.json"), "50")[0]), ".2f"),
      (lambda d: max(_tol_ratios(d, "25")[1], _tol_ratios(json_get(RESULTS, "walk_tolerance_n50.json"), "50")[1]), ".2f")]),
    ("benchmarks/README.md", "the walk at 600 Hz is {}-{}% slower than at 550 Hz on every network", "walk_symmetry.json",
     [(lambda d: min(_slowdown_600(d)), ".0f"), (lambda d: max(_slowdown_600(d)), ".0f")]),
    ("benchmarks/README.md", "every network walks at >= 0.8x the\n  replay at every rate ({}-{}x)", "walk_symmetry.json",
     [(lambda d: min(_fwd_ratios(d, "mirrored_pfn2500")), ".2f"), (lambda d: max(_fwd_ratios(d, "mirrored_pfn2500")), ".2f")]),
    ("benchmarks/README.md", "rate ({}-{} deg in 20 s)", "gait_speed.json",
     [(lambda d: _turning(d)[0], ".0f"), (lambda d: _turning(d)[1], ".0f")]),
    ("benchmarks/README.md", "it falls silent {}-{} ms after the cut", "self_sustaining.json",
     [(lambda d: min(x["runs_on_ms"] for x in _after_cut(d, "default")), ".0f"),
      (lambda d: max(x["runs_on_ms"] for x in _after_cut(d, "default")), ".0f")]),
    ("benchmarks/README.md", "at its own period of **{} ms**", "self_sustaining.json",
     [(lambda d: sorted({round(p) for x in _after_cut(d, "self_sustaining") for p in x["periods_after_cut_ms"][1:]}) == [1034] and 1034, "d")]),
    ("benchmarks/README.md", "the first cycle after the cut takes {}-{} ms", "self_sustaining.json",
     [(lambda d: min(x["periods_after_cut_ms"][0] for x in _after_cut(d, "self_sustaining")), ".0f"),
      (lambda d: max(x["periods_after_cut_ms"][0] for x in _after_cut(d, "self_sustaining")), ".0f")]),
    *[("benchmarks/README.md", f"| {row} | `{cfg}.toml` | " + " | ".join(["{} ({})"] * 4) + " | {}, {} ms |",
       f"speed_lever_{cfg}.json",
       [v for r in (300, 400, 500, 600) for v in (
           (lambda d, r=r: 100 * d["rates"][str(r)]["share_survives"], ".0f%"),
           (lambda d, r=r: 100 * d["rates"][str(r)]["neurons_same_count_worst_cycle"], ".1f%"))]
       + [(lambda d: 100 * d["accuracy_at_base_rate"]["share_learned"], ".0f%"),
          (lambda d: d["accuracy_at_base_rate"]["mean_shift_ms"], ".2f")])
      for row, cfg in (("both, trained over 250 + 500 Hz, 900 epochs", "levers_rates_2_900"),
                       ("both, trained over 250, 300, 400, 500, 600 Hz, 1500 epochs", "levers_rates_5_1500"))],
    ("benchmarks/README.md", "| both, trained at 250 Hz over the PFN and 2 copies jittered by 1 ms, 900 epochs | `speed_jitter.py` "
     "(below) | " + " | ".join(["{} ({})"] * 4) + " | {}, {} ms |", "speed_lever_levers_jitter_1ms.json",
     [v for r in (300, 400, 500, 600) for v in (
         (lambda d, r=r: 100 * d["rates"][str(r)]["share_survives"], ".0f%"),
         (lambda d, r=r: 100 * d["rates"][str(r)]["neurons_same_count_worst_cycle"], ".1f%"))]
     + [(lambda d: d["training"]["upstream_jitter"]["sd_ms"] == 1.0 and 100 * d["accuracy_at_base_rate"]["share_learned"], ".0f%"),
        (lambda d: d["accuracy_at_base_rate"]["mean_shift_ms"], ".2f")]),
    *[("benchmarks/README.md", f"| {row} | {n} | " + " | ".join(["{} ({})"] * 5) + " | {}, {} ms |", f"{name}.json",
       [v for r in (200, 300, 400, 500, 600) for v in (
           (lambda d, r=r: 100 * d["rates"][str(r)]["share_survives"], ".0f%"),
           (lambda d, r=r: 100 * d["rates"][str(r)]["neurons_same_count_worst_cycle"], ".1f%"))]
       + [(lambda d, n=n: d["n_targets"] == n and 100 * d["accuracy_at_base_rate"]["share_learned"], ".0f%"),
          (lambda d: d["accuracy_at_base_rate"]["mean_shift_ms"], ".2f")])
      for row, n, name in (
          ("constructed, aim only (`--residual-weight 0`)", 8, "speed_lever_construct_tonic_pfn_100"),
          ("constructed, residual weight 1, calibrated at 300-600 Hz", 8, "speed_lever_construct_tonic_pfn_100_rw1"),
          ("constructed, residual weight 0.5, calibrated at 200-600 Hz", 16, "speed_lever_construct16_rw05"),
          ("constructed, residual weight 0.75, calibrated at 300-600 Hz", 16, "speed_lever_construct16_rw075"),
          ("constructed, least residual within 1.5 ms of the aim (`--aim-window 1.5`), calibrated at 200-600 Hz", 16,
           "speed_lever_construct16_window15"),
          ("constructed, each weight tuned to aim (`--tune-latency`), residual weight 0.75, calibrated at 300-600 Hz", 16,
           "speed_lever_construct16_tuned"),
          ("the same, calibrated at 200-600 Hz", 16, "speed_lever_construct16_tuned_200_600"))],
    ("benchmarks/README.md", "pattern holds at 200, 300, 400 and 500 Hz and all are learned at 250 Hz ({} ms)",
     "speed_lever_construct16_tuned_200_600.json",
     [(lambda d: d["construction"]["tune_latency"] and d["construction"]["calibration_rates_hz"] == [200.0, 300.0, 400.0, 500.0, 600.0]
       and all(d["rates"][r]["share_survives"] == 1.0 for r in ("200", "300", "400", "500"))
       and d["accuracy_at_base_rate"]["share_learned"] == 1.0 and d["accuracy_at_base_rate"]["mean_shift_ms"], ".2f")]),
    ("benchmarks/README.md", "hold: {} of the neurons).", "speed_lever_construct16_tuned_200_600.json",
     [(lambda d: d["rates"]["600"]["share_survives"] == 0.0 and 100 * d["rates"]["600"]["neurons_same_count_worst_cycle"], ".1f%")]),
    ("benchmarks/README.md", "{} of 16 each), and at 250 Hz every target is learned with a", "speed_lever_construct16_tuned.json",
     [(lambda d: d["construction"]["tune_latency"] and d["n_targets"] == 16
       and d["accuracy_at_base_rate"]["share_learned"] == 1.0
       and min(16 * d["rates"][r]["share_survives"] for r in ("300", "400", "500")), ".0f")]),
    ("benchmarks/README.md", "  mean shift of {} ms (", "speed_lever_construct16_tuned.json",
     [(lambda d: d["accuracy_at_base_rate"]["mean_shift_ms"], ".2f")]),
    ("benchmarks/README.md", " ms ({} ms untuned)", "speed_lever_construct16_rw075.json",
     [(lambda d: d["accuracy_at_base_rate"]["mean_shift_ms"], ".2f")]),
    ("benchmarks/README.md", "| constructed readout on cycles 1-9, no training (`speed_construct.py`) | {} | {} | {} | {} | {} | - |",
     "speed_construct_startup16.json",
     [(lambda d: 100 * d["share_learned"], ".1f%"), (lambda d: d["mean_shift_ms"], ".2f"),
      (lambda d: 100 * d["share_learned_cycles_1_3"], ".1f%"), (lambda d: 100 * d["share_learned_cycles_1_9"], ".0f%"),
      (lambda d: 100 * d["startup_cycles_1_5"]["share_neurons_right"], ".1f%")]),
    ("benchmarks/README.md", "right in cycles 1-3 (mean shift {}, {}, {} ms) and in cycles 5-9 ({} ms)", "speed_construct_startup16.json",
     [(lambda d, c=c: d["per_cycle"][c]["mean_shift_ms"], ".2f") for c in (0, 1, 2)]
     + [(lambda d: max(x["mean_shift_ms"] for x in d["per_cycle"][4:]), ".2f")]),
    ("benchmarks/README.md", "in cycle 4 every one of them is off by {} ms on average", "speed_construct_startup16.json",
     [(lambda d: d["per_cycle"][3]["share_learned"] == 0.0 and d["per_cycle"][3]["mean_shift_ms"], ".2f")]),
    ("benchmarks/README.md", "| the same with each weight tuned to aim (`--tune-latency`) | {} | {} | {} | {} | {} | - |",
     "speed_construct_startup16_tuned.json",
     [(lambda d: d["construction"]["tune_latency"] and 100 * d["share_learned"], ".1f%"), (lambda d: d["mean_shift_ms"], ".2f"),
      (lambda d: 100 * d["share_learned_cycles_1_3"], ".1f%"), (lambda d: 100 * d["share_learned_cycles_1_9"], ".0f%"),
      (lambda d: 100 * d["startup_cycles_1_5"]["share_neurons_right"], ".1f%")]),
    ("benchmarks/README.md", "the steady cycles come to {} ms and cycles 1-3 stay\nright ({}, {}, {} ms), but cycle 4 is again off for "
     "every target ({} ms)", "speed_construct_startup16_tuned.json",
     [(lambda d: max(x["mean_shift_ms"] for x in d["per_cycle"][4:]), ".2f")]
     + [(lambda d, c=c: d["per_cycle"][c]["mean_shift_ms"], ".2f") for c in (0, 1, 2)]
     + [(lambda d: d["per_cycle"][3]["share_learned"] == 0.0 and d["per_cycle"][3]["mean_shift_ms"], ".2f")]),
    ("benchmarks/README.md", "the NPG's first cycles are {}, {}, {} and then {} ms\nlong before it locks at {} ms",
     "speed_construct_startup16_tuned.json",
     [(lambda d, c=c: d["startup_map"][c]["period_ms"], ".1f") for c in (0, 1, 2, 3)]
     + [(lambda d: max(x["period_ms"] for x in d["startup_map"][4:]) == min(x["period_ms"] for x in d["startup_map"][4:])
         and d["startup_map"][4]["period_ms"], ".1f")]),
    ("benchmarks/README.md", "In cycles 1-3 the PFN arrives {}-{} ms early (median) against its onset,\nand in cycle 4 {} ms late "
     "for most neurons (10th to 90th percentile {} to {} ms)", "speed_construct_startup16_tuned.json",
     [(lambda d: -max(x["pfn_move_median_ms"] for x in d["startup_map"][:3]), ".1f"),
      (lambda d: -min(x["pfn_move_median_ms"] for x in d["startup_map"][:3]), ".1f"),
      (lambda d: d["startup_map"][3]["pfn_move_median_ms"], ".1f"),
      (lambda d: d["startup_map"][3]["pfn_move_p10_ms"], ".1f"), (lambda d: d["startup_map"][3]["pfn_move_p90_ms"], ".1f")]),
    ("benchmarks/README.md", "Both stages took {} s on the 2 cores (`train_wall_s`", "walk_cpg.json",
     [(lambda d: d["train_wall_s"], ".0f")]),
    ("benchmarks/README.md", "chosen neurons' largest move across 300-600 Hz is {} ms (median)",
     "speed_lever_construct_tonic_pfn_100.json",
     [(lambda d: d["construction"]["residual_of_chosen"]["median_ms"], ".1f")]),
    ("benchmarks/README.md", "(two rates: {}-{}%, {} of 8 targets stopped;", "speed_lever_levers_rates_2_900.json",
     [(lambda d: 100 * min(d["training"]["share_neurons_right_by_tenth"][2:]), ".1f"),
      (lambda d: 100 * max(d["training"]["share_neurons_right_by_tenth"][2:]), ".1f"),
      (lambda d: sum(e >= 0 for e in d["training"]["stopped_epoch"]), "d")]),
    ("benchmarks/README.md", "five rates: {}-{}%, none stopped)", "speed_lever_levers_rates_5_1500.json",
     [(lambda d: 100 * min(d["training"]["share_neurons_right_by_tenth"][2:]), ".1f"),
      (lambda d: 100 * max(d["training"]["share_neurons_right_by_tenth"][2:]), ".1f"),
      (lambda d: all(e < 0 for e in d["training"]["stopped_epoch"]) or None, "")]),
    ("benchmarks/README.md", "| median / p90 of \\|error\\| | " + " | ".join(["{} / {}"] * 7) + " | {} / {} |",
     "pfn_timing_calibration.json",
     [v for w in ("0", "25", "50", "75", "100", "120", "135") for v in (
         (lambda d, w=w: d["calibration"]["per_weight"][w]["median_abs_ms"], ".2f"),
         (lambda d, w=w: d["calibration"]["per_weight"][w]["p90_abs_ms"], ".2f"))]
     + [(lambda d: d["calibration"]["per_weight"]["150"]["median_abs_ms"], ".0f"),
        (lambda d: d["calibration"]["per_weight"]["150"]["p90_abs_ms"], ".0f")]),
    ("benchmarks/README.md", "weights, or else its smallest |error|; every other neuron at the same grid weight, which ignores their weak mutual\n"
     "inhibition, so this is a bound): {}% of the neurons can be zeroed; the other {}% are late at every usable weight and\n"
     "keep a median |error| of {} ms (p90 {} ms). Over all neurons the p90 stays at {} ms", "pfn_timing_calibration.json",
     [(lambda d: 100 * d["calibration"]["per_neuron"]["share_with_zero_in_range"], ".0f"),
      (lambda d: 100 * d["calibration"]["per_neuron"]["share_without_zero"], ".0f"),
      (lambda d: d["calibration"]["per_neuron"]["residual_without_zero"]["median_abs_ms"], ".2f"),
      (lambda d: d["calibration"]["per_neuron"]["residual_without_zero"]["p90_abs_ms"], ".2f"),
      (lambda d: d["calibration"]["per_neuron"]["residual_all"]["p90_abs_ms"], ".2f")]),
    ("benchmarks/README.md", "The stop input (at 6 s) ends it within {} ms", "self_sustaining.json",
     [(lambda d: d["self_sustaining"]["last_npg_spike_with_stop_ms"] - d["self_sustaining"]["stop_input_at_ms"], ".1f")]),
    # the shipped walking CPG
    ("README.md", "within {} deg of its heading, at {}-{}x the distance of the gait replayed at the same period, its\n  distance "
     "rising with the rate (from {} cm at 200 Hz to {} cm at 600 Hz; no step below {}x the one\n  before), the pattern "
     "decoded within {}-{} deg at 200-550 Hz and {} deg at 600 Hz (`gait.json`)", "gait.json",
     [(lambda d: _all_speed_floors(d) and d["warmup_ms"] == 0.0 and max(_sweep_drift_max(d), abs(d["cpg_ramp"]["heading_drift_deg"])), ".1f"),
      (lambda d: min(_fwd_over_replay(d)), ".2f"), (lambda d: max(_fwd_over_replay(d)), ".2f"),
      (lambda d: d["cpg_rate_sweep"][0]["forward_cm_20s"], ".1f"), (lambda d: d["cpg_rate_sweep"][-1]["forward_cm_20s"], ".1f"),
      (lambda d: min(_steps(d)), ".2f"), (lambda d: min(_sweep_rmse(d, 200, 550)), ".1f"),
      (lambda d: max(_sweep_rmse(d, 200, 550)), ".1f"), (lambda d: _sweep_rmse(d, 600, 600)[0], ".1f")]),
    ("README.md", "loses no frame and none of\n  {} servo pulses is off the commanded angle by more than 1 deg (largest {} deg; "
     "`deploy_walking_cpg.json`)", "deploy_walking_cpg.json",
     [(lambda d: d["walking_cpg_firmware_simavr"]["lost"] == 0 and d["walking_cpg_firmware_simavr"]["pulses_over_1deg"] == 0
       and d["walking_cpg_firmware_simavr"]["pulses_compared"], "d"),
      (lambda d: d["walking_cpg_firmware_simavr"]["follow_error_deg_max"], ".2f")]),
    ("README.md", "so even played perfectly it sped up {}x from 250 to\n500 Hz where 90% of the gait's gain is {}x ({}x on "
     "the network, `walk_symmetry_window_pfn500.json`)", "walk_tolerance.json",
     [(lambda d: _code_gain(d), ".2f"), (lambda d: _gain_needed(json_get(RESULTS, "gait.json")), ".2f"),
      (lambda d: _gain_of(json_get(RESULTS, "walk_symmetry_window_pfn500.json"), "mirrored_window", "0"), ".2f")]),
    ("README.md", "From 250\n  to 500 Hz it speeds up {}x, the replayed gait {}x.", "gait.json",
     [(lambda d: all(d["floors"].values()) and d["speed_ratio_500_over_250"], ".2f"),
      (lambda d: d["replay_speed_ratio_same_periods"], ".2f")]),
    ("README.md", "live at {}-{}x real time\nwhile streaming here, {}-{}x the learned CPG's in the same rounds", "deploy_walking_cpg.json",
     [(lambda d: min(d["rtf_per_round"]["walking"]), ".2f"), (lambda d: max(d["rtf_per_round"]["walking"]), ".2f"),
      (lambda d: min(d["rtf_over_learned_per_round"]), ".2f"), (lambda d: max(d["rtf_over_learned_per_round"]), ".2f")]),
    ("README.md", "every floor of the sweep holds on {} of 3 with the default 500 PFN neurons per phase\n"
     "(`walk_symmetry_window_leaky.json`; network 2 turns by {} deg at 350 Hz and walks {}% slower at 450 Hz than at\n400)",
     "walk_symmetry_window_leaky.json",
     [(lambda d: d["variants"]["mirrored_window_leaky"]["summary"]["networks_meeting_every_floor"], "d"),
      (lambda d: d["variants"]["mirrored_window_leaky"]["runs"]["2"]["cpg_rate_sweep"][3]["heading_drift_deg"], ".1f"),
      (lambda d: 100 * (1 - d["variants"]["mirrored_window_leaky"]["runs"]["2"]["cpg_rate_sweep"][5]["forward_cm_20s"]
                        / d["variants"]["mirrored_window_leaky"]["runs"]["2"]["cpg_rate_sweep"][4]["forward_cm_20s"]), ".0f")]),
    ("README.md", "on all three with 2500 (`walk_symmetry_window.json`), which decodes\n600 Hz within {} deg", "walk_symmetry_window.json",
     [(lambda d: d["variants"]["mirrored_pfn2500_window"]["summary"]["networks_meeting_every_floor"] == 3
       and max(run["cpg_rate_sweep"][-1]["decoded_rmse_deg"] for run in d["variants"]["mirrored_pfn2500_window"]["runs"].values()), ".1f")]),
    ("README.md", "walks straight\nat every rate but drops by {}-{}% from 550 to 600 Hz (`walk_symmetry.json`)", "walk_symmetry.json",
     [(lambda d: d["variants"]["mirrored_pfn2500"]["summary"]["networks_straight_everywhere"] == 3 and min(_slowdown_600(d)), ".0f"),
      (lambda d: max(_slowdown_600(d)), ".0f")]),
    *[("benchmarks/README.md", "{}", "gait.json", [(lambda d, k=k: _sweep_row(d["cpg_rate_sweep"][k]), "s")]) for k in range(9)],
    ("benchmarks/README.md", "| ramp 250 -> 500 Hz (0.5 s steps) | | {} cm | {} deg | no | {} deg | |", "gait.json",
     [(lambda d: not d["cpg_ramp"]["fell"] and d["cpg_ramp"]["forward_cm_20s"], ".1f"),
      (lambda d: d["cpg_ramp"]["heading_drift_deg"], "+.1f"), (lambda d: d["cpg_ramp"]["decoded_rmse_deg"], ".1f")]),
    ("benchmarks/README.md", "seventh round): {}% of the desired spikes\nhave no candidate on this PFN", "walk_cpg_shipped.json",
     [(lambda d: 100 * d["construction"]["window_margin"]["share_outside"], ".1f")]),
    ("benchmarks/README.md", "Against the speed floors (`speed_floors` in `gait.json`), **all met**", "gait.json",
     [(lambda d: _all_speed_floors(d) or None, "")]),
    ("benchmarks/README.md", "the CPG at 250 Hz at {}x the replay's speed, the\nreplay's gain {}x (>= 1.25), and the CPG's gain from "
     "250 to 500 Hz {}x against the {}x that 90% of\nthe replay's gain asks", "gait.json",
     [(lambda d: all(d["floors"].values()) and d["cpg_speed_over_replay"], ".2f"),
      (lambda d: d["replay_speed_ratio_same_periods"], ".3f"), (lambda d: d["speed_ratio_500_over_250"], ".3f"),
      (lambda d: _gain_needed(d), ".3f")]),
    ("benchmarks/README.md", "missed the gain floor: {}x (`walk_symmetry_window_pfn500.json`, network 0)",
     "walk_symmetry_window_pfn500.json", [(lambda d: _gain_of(d, "mirrored_window", "0"), ".3f")]),
    ("benchmarks/README.md", "walk {} and {} cm at 250 and 500 Hz (gain\n{}x, `walk_tolerance.json`'s zero-offset row), and with 50 motor neurons per "
     "joint {} and {} cm ({}x,", "walk_tolerance.json",
     [(lambda d: _code_walk(d, 250), ".1f"), (lambda d: _code_walk(d, 500), ".1f"), (lambda d: _code_gain(d), ".3f"),
      (lambda d: _code_walk(json_get(RESULTS, "walk_tolerance_n50.json"), 250), ".1f"),
      (lambda d: _code_walk(json_get(RESULTS, "walk_tolerance_n50.json"), 500), ".1f"),
      (lambda d: _code_gain(json_get(RESULTS, "walk_tolerance_n50.json")), ".3f")]),
    ("benchmarks/README.md", "streaming is {}-{}x, {}-{}x the learned CPG's in the same rounds ({}-{}x)", "deploy_walking_cpg.json",
     [(lambda d: min(d["rtf_per_round"]["walking"]), ".2f"), (lambda d: max(d["rtf_per_round"]["walking"]), ".2f"),
      (lambda d: min(d["rtf_over_learned_per_round"]), ".2f"), (lambda d: max(d["rtf_over_learned_per_round"]), ".2f"),
      (lambda d: min(d["rtf_per_round"]["learned"]), ".2f"), (lambda d: max(d["rtf_per_round"]["learned"]), ".2f")]),
]


def _fmt(v, spec: str) -> str:
    if spec == "":
        if v is None:
            raise ValueError("the results do not bear this out")
        return ""
    if spec.endswith("%"):
        return format(v, spec[:-1]) + "%"
    return format(v, spec)


def check(claims=CLAIMS, root=ROOT) -> list[str]:
    """Every claim that does not hold, as a message naming the document, the figure and the results file."""
    bad = []
    docs: dict = {}
    for doc, text, results, values in claims:
        if doc not in docs:
            docs[doc] = open(os.path.join(root, doc)).read()
        try:
            with open(os.path.join(root, "benchmarks", "results", results)) as f:
                d = json.load(f)
            filled = text.format(*[_fmt(fn(d), spec) for fn, spec in values])
        except (OSError, KeyError, TypeError, ValueError) as e:
            bad.append(f"{doc}: {text!r}: cannot read it from results/{results}: {e!r}")
            continue
        if filled not in docs[doc]:
            bad.append(f"{doc}: expected {filled!r} (from results/{results}); the document says otherwise")
    return bad


#: the script that writes each results file (a name's prefix stands for every file that starts with it)
MADE_BY = {"simulate": "simulate.py", "scaling": "scaling.py", "gait_speed": "gait.py --sweep-only",
           "gait": "gait.py", "walk_cpg": "walk_cpg.py", "walk_cpg_shipped": "walk_cpg.py --shipped", "walk_gap": "walk_gap.py", "walk_symmetry": "walk_symmetry.py", "walk_symmetry_ecea43c": "walk_symmetry.py",
           "walk_tolerance": "walk_tolerance.py",
           "deploy": "deploy.py", "deploy_walking_cpg": "deploy.py --only-walking-cpg",
           "self_sustaining": "self_sustaining.py", "random_targets": "random_targets.py", "vs_nest": "vs_nest.py",
           "speed_modulation": "speed_modulation.py", "speed_lever": "speed_modulation.py --dir", "pfn_timing":
           "pfn_timing.py", "motor_warp": "motor_warp.py", "gpu": "gpu.py", "epoch_profile": "epoch_profile.py",
           "speed_construct": "speed_construct.py --judge", "pfn_timing_calibration": "pfn_timing.py --calibrate",
           "end_to_end": "end_to_end.py"}
INDEX_START, INDEX_END = "<!-- results index: python benchmarks/claims.py --index -->", "<!-- end of the results index -->"


def made_by(name: str) -> str | None:
    stem = name.rsplit(".", 1)[0]
    best = max((k for k in MADE_BY if stem == k or stem.startswith(k + "_")), key=len, default=None)
    return MADE_BY.get(best)


def index_table(root=ROOT) -> str:
    """The table of every JSON results file: the script that made it, its commit (``+`` where the tree had
    uncommitted changes), the CPU and the versions it records."""
    rows = ["| results file | made by | commit | CPU (cores) | jax | NEST | MuJoCo |", "|---|---|---|---|---|---|---|"]
    for name in sorted(os.listdir(RESULTS if root == ROOT else os.path.join(root, "benchmarks", "results"))):
        if not name.endswith(".json"):
            continue
        with open(os.path.join(root, "benchmarks", "results", name)) as f:
            d = json.load(f)
        p = d.get("provenance") if isinstance(d, dict) else None
        if p is None:
            rows.append(f"| `{name}` | `{made_by(name)}` | (not recorded) | | | | |")
            continue
        v = p.get("versions", {})
        commit = (p.get("commit") or "?") + ("+" if p.get("tree_dirty") else "")
        rows.append(f"| `{name}` | `{made_by(name)}` | {commit} | {p.get('cpu', '?')} ({p.get('cpu_count', '?')}) | "
                    f"{v.get('jax') or '-'} | {v.get('nest-simulator') or '-'} | {v.get('mujoco') or '-'} |")
    return "\n".join(rows)


def main() -> int:
    if sys.argv[1:] == ["--index"]:
        print(index_table())
        return 0
    bad = check()
    for b in bad:
        print(b, file=sys.stderr)
    print(f"{len(CLAIMS) - len(bad)} of {len(CLAIMS)} claims match their results files")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
