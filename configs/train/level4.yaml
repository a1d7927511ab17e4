# Level 4 (keep lane, in a population of levels 0..3): `make train-level LEVEL=4` reads this
# file, then --config, then --set.  Keep-lane episodes are short (the ego passes the blocked car
# from at most 30 m behind it), so a smaller budget than level 1's serves.
total_timesteps: 500000
agent:
  n_steps: 3                      # n-step returns, as level 1's shipped run
  learning_rate: 0.00025
  learning_rate_final: 0.000025
  exploration_initial_eps: 0.3   # starts from level 2's weights
