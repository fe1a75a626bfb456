"""AC-State: discover an agent's control-endogenous latent state from raw observations.

The multi-step inverse model with an information bottleneck (Lamb et al.) learns an
encoder whose discrete codes keep what the agent's actions control and discard the
exogenous noise. This package holds data collection, the encoder and its training,
metrics against ground truth, a count-based latent MDP with a planner, and wrappers
that give any Gymnasium env's latent state to Stable-Baselines3 agents.
"""

__version__ = "0.1.0"
