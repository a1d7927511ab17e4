# Level 5 (merging, in a population of levels 0..4), starting from level 3's weights:
# `make train-level LEVEL=5` reads this file, then --config, then --set.
total_timesteps: 600000
agent:
  n_steps: 3                      # n-step returns, as level 1's shipped run
  learning_rate: 0.00025
  learning_rate_final: 0.000025
  exploration_initial_eps: 0.3   # a warm start explores less
