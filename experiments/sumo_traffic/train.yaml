# Level 1 (merging, against level-0 traffic) trained in SUMO traffic: the settings of the shipped
# experiments/curriculum/policies/level1/ (configs/train/level1.yaml), with the level-0 cars driven by SUMO itself
# (docs/traffic.md). Its own store and runs folder, so it never touches the shipped level 1:
#   make train-level LEVEL=1 ARGS="--config experiments/sumo_traffic/train.yaml --store experiments/sumo_traffic/policies --runs runs/sumo_traffic"
# (`make train-level` reads configs/train/level1.yaml, then this file on top, then --set overrides.)
total_timesteps: 1000000
agent:
  n_steps: 3                      # n-step returns (with prioritized replay)
  learning_rate: 0.00025
  learning_rate_final: 0.000025   # linear decay over the run
env:
  learned_after_passing: policy   # as level 1's record reads (no learned car drives in its traffic)
  traffic: sumo
