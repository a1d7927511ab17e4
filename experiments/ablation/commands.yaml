# The command lines that produced this experiment's files, as they were run from the repository root.
# Recorded by the commands themselves (levelk_sumo/experiments.py); `python -m levelk_sumo.cli experiment
# ablation` runs them again in this order.  outputs: file or folder (relative to the experiment) -> command.
notes:
  about: 'Vanilla DQN at level 1 with the full agent''s budget: no double Q, no prioritized replay, no dueling head, 1-step targets.'
outputs:
  policies/seed0/level1: python -m levelk_sumo.cli train-level --level 1 --store experiments/ablation/policies --runs runs/ablation --set agent.double_q=false --set agent.prioritized_replay=false --set agent.dueling=false --set agent.n_steps=1
  policies/seed0/level1/evaluation.json: python -m levelk_sumo.cli evaluate-level --level 1 --episodes 2000 --store experiments/ablation/policies --readme-section ablation --update-readme
  section:ablation_figure: python -m levelk_sumo.cli plots --ablation experiments/ablation/policies --update-readme
