# Level 1 (merging, against level-0 traffic): the settings of the shipped policies/level1/.
# `make train-level LEVEL=1` reads this file, then --config, then --set overrides.
total_timesteps: 1000000
agent:
  n_steps: 3                      # n-step returns (with prioritized replay)
  learning_rate: 0.00025
  learning_rate_final: 0.000025   # linear decay over the run
env:
  # No learned car drives in level 1's traffic, so this changes nothing in its training; it is
  # pinned to the value its record reads as (trained before the field existed).
  learned_after_passing: policy
