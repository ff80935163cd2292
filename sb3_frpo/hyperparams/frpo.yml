# FRPO hyperparameters in the RL Zoo's format (python -m sb3_frpo.zoo train --algo frpo --env ENV).
# The paper's online settings: Pearson, the divergence the paper found best online (Table 2), and tau = 1, the policy
# steps' default temperature. Everything else is FRPO's constructor default (see the FRPO docstring), which follows AWR where
# the paper is silent. That default is the per-state policy step, which solves lambda per state: the paper's
# target_clip_ratio (C_target, 0.15) and lambda_lr (beta, 0.1) steer the replay step's lambda, and are its defaults,
# so the paper's Algorithm 1 as written is -params policy_step:"'replay'".
# Numbers are written so that PyYAML reads them as numbers (!!float for exponents).

default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  divergence: 'pearson'

# Discrete actions (categorical policy): every action weighted with its exact per-state normalization
# (policy_step: per_state), as in the CartPole/Acrobot runs of docs/results_discrete_her.md. CartPole-v1 takes a learning rate
# from 1e-3 decaying linearly to 0 (with the constant default 3e-4 one seed of two fell from 500 to 371 at the last
# evaluation, and lin_3e-4 learned too slowly: 208 at 50k); Acrobot-v1 FRPO's defaults.
CartPole-v1:
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  divergence: 'pearson'
  policy_step: 'per_state'
  learning_rate: lin_1e-3

Acrobot-v1:
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  divergence: 'pearson'
  policy_step: 'per_state'

# Classic control
Pendulum-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  divergence: 'pearson'

MountainCarContinuous-v0:
  n_timesteps: 50000
  policy: 'MlpPolicy'
  divergence: 'pearson'
  learning_starts: 1000

LunarLanderContinuous-v3:
  n_timesteps: !!float 5e5
  policy: 'MlpPolicy'
  divergence: 'pearson'
  learning_starts: 10000
  batch_size: 256

InvertedPendulum-v5:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  divergence: 'pearson'
  learning_starts: 1000

InvertedDoublePendulum-v5:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  divergence: 'pearson'
  learning_starts: 1000

# MuJoCo locomotion, 1M steps as in the paper; learning_starts as the zoo's SAC entries. These entries train the
# setting the docs recommend online (sb3_frpo.RECOMMENDED_ONLINE: the per-state policy step, bf16 where the CPU or
# GPU has it natively; the per-state step's rows on docs/results_online.md, whose online suite settles its defaults).
# The paper's Algorithm 1 is one -params away: -params policy_step:"'replay'" precision:"'float32'" (the replay
# step's C_target and beta default to the paper's).
HalfCheetah-v5: &mujoco-defaults
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  divergence: 'pearson'
  learning_starts: 10000
  batch_size: 256
  learning_rate: !!float 3e-4
  policy_step: 'per_state'
  precision: 'auto'

Hopper-v5:
  <<: *mujoco-defaults

Walker2d-v5:
  <<: *mujoco-defaults

Ant-v5:
  <<: *mujoco-defaults

Humanoid-v5:
  <<: *mujoco-defaults
  n_timesteps: !!float 2e6
