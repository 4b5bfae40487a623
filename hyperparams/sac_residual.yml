# rl-baselines3-zoo hyperparameters for the headline residual (SAC on dob-ctc), the env puma-train builds for
#   puma-train --algo sac --residual-on dob-ctc --residual-budget 1e-3 --nominal-fraction 0.25 --residual-cost 0.05
#              --net 64,64 --ent-coef auto_1e-4 --target-std 0.05 ...
# Run it with
#   python -m rl_zoo3.train --algo sac --env PumaTrackingOuterLoopTrain-v0 \
#       --gym-packages puma_envs --conf-file hyperparams/sac_residual.yml
# The wrappers below are the ones puma-train stacks, in its order; tests/test_zoo.py checks that both
# paths give the same env, bit for bit. Three training options have no zoo equivalent and are
# puma-train's alone: the zero-initialized actor (--residual-init zero), acting with that actor
# during learning_starts (--warmup policy) and the critic-only start (--actor-delay).
PumaTrackingOuterLoopTrain-v0:
  n_timesteps: !!float 1.5e5
  policy: 'MlpPolicy'
  env_kwargs:
    action_repeat: 10
    observation_extras: [tracking_error, error_integral, previous_action]
    reward_weights: {tracking: 100.0, velocity: 0.0, effort: 0.1, divergence: 100.0}
  env_wrapper:
    - puma_envs.mix.ScenarioMix:
        scenarios: [train, train-nominal]
        fraction: 0.25
    - controllers.residual.ResidualAction:
        base: dob-ctc
        budget: 0.001
    - controllers.residual.ResidualCost:
        weight: 0.05
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  gamma: 0.98
  buffer_size: 300000
  learning_starts: 5000
  ent_coef: 'auto_0.0001'
  # The entropy of a Gaussian with std 0.05 per action: 6 (ln(2 pi e)/2 + ln 0.05).
  target_entropy: -9.460762442095909
  policy_kwargs: "dict(net_arch=[64, 64])"
