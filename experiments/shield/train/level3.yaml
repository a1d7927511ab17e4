# Level 3 with the fail-safe shield (docs/model.md section 12, "The fail-safe shield"): the shipped
# level 3's settings (configs/train/level3.yaml, which train-level reads first anyway) plus
# env.safety.mode: shield, trained into its own store root, e.g.
#   python -m levelk_sumo.cli train-level --level 3 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level3.yaml
# The agent is not masked (agent.safety: none): it requests its greedy action, the env replaces it when
# the shield refuses it, and the replay buffer keeps the requested action (docs/model.md says why).
# tests/envs/test_shield_env.py checks that this file is configs/train/level3.yaml plus the shield.
total_timesteps: 600000
agent:
  n_steps: 3                      # n-step returns, as level 1's shipped run
  learning_rate: 0.00025
  learning_rate_final: 0.000025
  exploration_initial_eps: 0.3   # a warm start explores less
env:
  safety:
    mode: shield                  # the fail-safe shield replaces a refused action (docs/model.md section 12)
    shield_penalty: 0.05          # taken off each decision the shield steps in (reward component shield_intervention)
