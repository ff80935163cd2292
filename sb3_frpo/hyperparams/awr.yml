# AWR (Peng et al., 2019) in the RL Zoo's format: python -m sb3_frpo.zoo train --algo awr --env Hopper-v5 -f logs/
# AWR's defaults are its authors' Hopper config (sb3_frpo.AWR; xbpeng/awr awr_configs.py at 748452d); per env, what
# awr_configs.py sets otherwise: the actor's learning rate (actor_stepsize: lines 5, 31, 83, 135 for Ant,
# HalfCheetah, Humanoid, Walker2d) and sigma 0.2 on Ant (action_std, line 10). 1M steps: the budget of the Results
# page's Table 2 (AWR's own README trains about 41M).
Hopper-v5:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'

HalfCheetah-v5:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 5e-5

Walker2d-v5:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 2.5e-5

Ant-v5:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 5e-5
  policy_kwargs: "dict(fixed_std=0.2)"

Humanoid-v5:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-5
