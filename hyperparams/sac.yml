# rl-baselines3-zoo hyperparameters for puma-envs (SAC), the settings puma-train uses.
#   python -m rl_zoo3.train --algo sac --env PumaTrackingOuterLoopTrain-v0 \
#       --gym-packages puma_envs --conf-file hyperparams/sac.yml
# env_kwargs mirror baselines/learning/train.py (TRAIN_REWARD_WEIGHTS, a 10 ms policy
# period, every observation extra); tests/test_zoo.py checks they agree.
# Torque-mode entries rescale over the whole torque box (RescaleAction); puma-train
# maps a unit action to ~4000 rad/s^2 per joint instead (TORQUE_ACCEL_SCALE), which
# has no zoo wrapper: expect an exploring torque-mode agent to spin the wrist up.
PumaTrackingOuterLoopTrain-v0: &puma
  n_timesteps: !!float 2.5e5
  policy: 'MlpPolicy'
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
  buffer_size: 300000
  learning_starts: 5000
  policy_kwargs: "dict(net_arch=[256, 256])"

PumaTrackingTrain-v0:
  <<: *puma
