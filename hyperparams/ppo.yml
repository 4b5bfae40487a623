# rl-baselines3-zoo hyperparameters for puma-envs (PPO), the settings puma-train uses.
#   python -m rl_zoo3.train --algo ppo --env PumaTrackingTrain-v0 \
#       --gym-packages puma_envs --conf-file hyperparams/ppo.yml
# env_kwargs mirror baselines/learning/train.py; tests/test_zoo.py checks they agree.
# Torque-mode entries rescale over the whole torque box (RescaleAction); puma-train
# maps a unit action to ~4000 rad/s^2 per joint instead (TORQUE_ACCEL_SCALE), which
# has no zoo wrapper: expect an exploring torque-mode agent to spin the wrist up.
PumaTrackingTrain-v0: &puma
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  n_envs: 4
  env_kwargs:
    action_repeat: 10
    observation_extras: [tracking_error, error_integral, previous_action]
    reward_weights: {tracking: 100.0, velocity: 0.0, effort: 0.1, divergence: 100.0}
  env_wrapper:
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  gamma: 0.98
  n_steps: 512
  batch_size: 256
  gae_lambda: 0.95
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[256, 256], log_std_init=-1.0)"

PumaTrackingOuterLoopTrain-v0:
  <<: *puma
