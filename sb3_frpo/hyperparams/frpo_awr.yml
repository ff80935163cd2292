# The paper's Algorithm 1 on AWR's implementation: sb3_frpo.AWR_RECIPE in the RL Zoo's format, where every
# choice is cited (xbpeng/awr awr_configs.py, learning/awr_agent.py, learning/rl_agent.py). Train it with
#     python -m sb3_frpo.zoo train --algo frpo --env Hopper-v5 -f logs/ --conf-file <this file>
# AWR itself: --algo awr (hyperparams/awr.yml). Per env, AWR's own settings
# (sb3_frpo.awr_recipe(env_id); awr_configs.py at 748452d): the actor's learning rate (actor_stepsize: Hopper 1e-4,
# lines 5, 31, 83, 135 for Ant, HalfCheetah, Humanoid, Walker2d) and sigma 0.2 on Ant (action_std, line 10).
Hopper-v5: &awr-recipe
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  divergence: 'pearson'
  policy_step: 'replay'
  policy_step_kwargs: {temperature: 1.0, max_weight: 20.0, action_bound_penalty: 10.0}
  buffer_size: 50000
  train_freq: 2048
  learning_starts: 0
  critic_gradient_steps: 200
  actor_gradient_steps: 1000
  batch_size: 256
  learning_rate: !!float 1e-4
  critic_learning_rate: !!float 1e-2
  gamma: 0.99
  policy_kwargs: "dict(net_arch=[128, 64], optimizer_class=th.optim.SGD, optimizer_kwargs=dict(momentum=0.9), fixed_std=0.4, actor_init_output_scale=0.01, squash_mean=False, clip_actions=False, value_output_scale=100.0, normalize_observations=True, normalizer_samples=300000)"

HalfCheetah-v5:
  <<: *awr-recipe
  learning_rate: !!float 5e-5

Walker2d-v5:
  <<: *awr-recipe
  learning_rate: !!float 2.5e-5

Ant-v5:
  <<: *awr-recipe
  learning_rate: !!float 5e-5
  policy_kwargs: "dict(net_arch=[128, 64], optimizer_class=th.optim.SGD, optimizer_kwargs=dict(momentum=0.9), fixed_std=0.2, actor_init_output_scale=0.01, squash_mean=False, clip_actions=False, value_output_scale=100.0, normalize_observations=True, normalizer_samples=300000)"

Humanoid-v5:
  <<: *awr-recipe
  learning_rate: !!float 1e-5
