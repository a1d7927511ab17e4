# Level 3 with the safety layer (docs/safety.md, docs/model.md section 12): the shipped level 3's
# settings (configs/train/level3.yaml, which train-level reads first anyway) plus agent.safety: mask,
# trained into its own store root, e.g.
#   python -m levelk_sumo.cli train-level --level 3 --store experiments/masked/policies --config experiments/masked/train/level3.yaml
# tests/training/test_masked_training.py checks that this file is level3.yaml plus the mask.
total_timesteps: 600000
agent:
  safety: mask                    # the safety layer: greedy, exploration and double-Q target on its masks
  n_steps: 3                      # n-step returns, as level 1's shipped run
  learning_rate: 0.00025
  learning_rate_final: 0.000025
  exploration_initial_eps: 0.3   # a warm start explores less
