"""The learner's networks (paper Fig. 3): automaton, per-mode beta-VAEs, actor, critics."""
