"""PPO maths for the multi-critic learner (paper appendix A): GAE, losses, adaptive lr."""
