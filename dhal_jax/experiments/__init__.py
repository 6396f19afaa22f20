"""Small self-contained experiments that exercise the learner's modules (paper appendix)."""
