"""Classical control laws for the PUMA benchmark (pure numpy).

Computed torque control and predictive functional control arrive with their
issue; this package depends on ``puma_envs`` only, never on SB3 or torch.
"""
