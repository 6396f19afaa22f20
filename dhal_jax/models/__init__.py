"""The learner's networks (paper Fig. 3): automaton, per-mode beta-VAEs, actor, critics; and
the Sec. V-C baselines' DreamWaQ estimator and RND curiosity networks."""
