"""ReSuMe batch training of the PFN->motor weights: upstream, motor layer, rule, targets, checkpoints, the full-network judge, presets."""
