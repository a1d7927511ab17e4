# Level 2 (keep lane, in a population of levels 0..1): `make train-level LEVEL=2` reads this
# file, then --config, then --set.  Keep-lane episodes are short (the ego passes the blocked car
# from at most 30 m behind it), so a smaller budget than level 1's serves.
total_timesteps: 500000
agent:
  n_steps: 3                      # n-step returns, as level 1's shipped run
  learning_rate: 0.00025
  learning_rate_final: 0.000025
env:
  # The shipped level 2 was trained before `cruise` became the default.  Its evaluation is the
  # same under both settings (the same counts, mean reward and mean time on the 500 seeds of
  # `make evaluate-level LEVEL=2`), so it was not retrained.
  learned_after_passing: policy
