# Level 1 with the fail-safe shield (docs/model.md section 12, "The fail-safe shield"): the shipped
# level 1's settings (configs/train/level1.yaml, which train-level reads first anyway) plus
# env.safety.mode: shield, trained into its own store root, e.g.
#   python -m levelk_sumo.cli train-level --level 1 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level1.yaml
# The agent is not masked (agent.safety: none): it requests its greedy action, the env replaces it when
# the shield refuses it, and the replay buffer keeps the requested action (docs/model.md says why).
# tests/envs/test_shield_env.py checks that this file is configs/train/level1.yaml plus the shield.
total_timesteps: 1000000
agent:
  n_steps: 3                      # n-step returns (with prioritized replay)
  learning_rate: 0.00025
  learning_rate_final: 0.000025   # linear decay over the run
env:
  # No learned car drives in level 1's traffic, so this changes nothing in its training; it is
  # pinned to the value its record reads as (trained before the field existed).
  learned_after_passing: policy
  safety:
    mode: shield                  # the fail-safe shield replaces a refused action (docs/model.md section 12)
    shield_penalty: 0.05          # taken off each decision the shield steps in (reward component shield_intervention)
