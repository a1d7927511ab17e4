# Level 1 with the safety layer (docs/safety.md, docs/model.md section 12): the shipped level 1's
# settings (configs/train/level1.yaml, which train-level reads first anyway) plus agent.safety: mask,
# trained into its own store root, e.g.
#   python -m levelk_sumo.cli train-level --level 1 --store experiments/masked/policies --config experiments/masked/train/level1.yaml
# tests/training/test_masked_training.py checks that this file is level1.yaml plus the mask.
total_timesteps: 1000000
agent:
  safety: mask                    # the safety layer: greedy, exploration and double-Q target on its masks
  n_steps: 3                      # n-step returns (with prioritized replay)
  learning_rate: 0.00025
  learning_rate_final: 0.000025   # linear decay over the run
env:
  # No learned car drives in level 1's traffic, so this changes nothing in its training; it is
  # pinned to the value its record reads as (trained before the field existed).
  learned_after_passing: policy
