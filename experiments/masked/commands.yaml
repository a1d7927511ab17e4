# The command lines that produced this experiment's files, as they were run from the repository root.
# Recorded by the commands themselves (levelk_sumo/experiments.py); `python -m levelk_sumo.cli experiment
# masked` runs them again in this order.  outputs: file or folder (relative to the experiment) -> command.
notes:
  about: 'Merging levels 1, 3 and 5 trained with the action mask (safety: mask), and compared with the unmasked levels.'
outputs:
  policies/seed0/level1: python -m levelk_sumo.cli train-level --level 1 --store experiments/masked/policies --runs runs/masked --config experiments/masked/train/level1.yaml
  policies/seed0/level2: python -m levelk_sumo.cli train-level --level 3 --store experiments/masked/policies --runs runs/masked --config experiments/masked/train/level3.yaml
  policies/seed0/level3: python -m levelk_sumo.cli train-level --level 3 --store experiments/masked/policies --runs runs/masked --config experiments/masked/train/level3.yaml
  policies/seed0/level4: python -m levelk_sumo.cli train-level --level 5 --store experiments/masked/policies --runs runs/masked --config experiments/masked/train/level5.yaml
  policies/seed0/level5: python -m levelk_sumo.cli train-level --level 5 --store experiments/masked/policies --runs runs/masked --config experiments/masked/train/level5.yaml
  results/matrix: python -m levelk_sumo.cli evaluate --levels 1,3,5 --policy-store experiments/masked/policies --episodes 500 --out experiments/masked/results/matrix
  results/safety/comparison.json: python -m levelk_sumo.cli safety-table --masked experiments/masked/results/matrix --update-readme
  results/safety/own_population: python -m levelk_sumo.cli safety-own --update-readme
  results/safety/safety_causes.json: python -m levelk_sumo.cli safety-causes --episodes 500 --seed 2000000 --update-readme
  results/safety/safety_causes_idm.json: python -m levelk_sumo.cli safety-causes --episodes 500 --seed 2000000 --set safety.neighbour_front=idm --readme-section safety_causes_idm --update-readme
  results/safety/safety_causes_h4.json: python -m levelk_sumo.cli safety-causes --episodes 500 --seed 2000000 --set safety.horizon=4.0 --readme-section safety_causes_h4 --update-readme
  results/safety/safety_causes_keep_plan.json: python -m levelk_sumo.cli safety-causes --episodes 500 --seed 2000000 --set safety.fallback=keep_plan --readme-section safety_causes_keep_plan --update-readme
  results/matrix_dense: python -m levelk_sumo.cli evaluate --levels 1,3,5 --policy-store experiments/masked/policies --episodes 500 --set scene.gap=[0.4,3.0] --out experiments/masked/results/matrix_dense
  results/matrix_dense_unmasked: python -m levelk_sumo.cli evaluate --levels 1,3,5 --episodes 500 --set scene.gap=[0.4,3.0] --out experiments/masked/results/matrix_dense_unmasked
  results/safety/comparison_dense.json: python -m levelk_sumo.cli safety-table --unmasked experiments/masked/results/matrix_dense_unmasked --masked experiments/masked/results/matrix_dense --readme-section safety_dense --update-readme
