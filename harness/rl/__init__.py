"""harness.rl: RL-Base and RL-HSN, social norms as rewards (Supp. Note 7).

:mod:`~harness.rl.rewards` (eqs. S7-S17, Table S9), :mod:`~harness.rl.policy` (the student-LSTM
actor-critic for Stable-Baselines3, eq. S5), :mod:`~harness.rl.train` (PPO, Table S8;
checkpoints and resume) and :mod:`~harness.rl.metrics` (Fig. S12). The trained agent plays as
``rl:<dir>`` (:mod:`harness.policies.rl`). Modules import their heavy dependencies themselves.
"""
