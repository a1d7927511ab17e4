# The command lines that produced this experiment's files, as they were run from the repository root.
# Recorded by the commands themselves (levelk_sumo/experiments.py); `python -m levelk_sumo.cli experiment
# shield` runs them again in this order.  outputs: file or folder (relative to the experiment) -> command.
notes:
  about: 'Merging levels 1, 3 and 5 trained with the fail-safe shield (safety.mode: shield), to be compared with the unmasked and masked levels. Levels 1, 3 and 5 trained.'
outputs:
  policies/seed0/level1: python -m levelk_sumo.cli train-level --level 1 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level1.yaml
  policies/seed0/level2: python -m levelk_sumo.cli train-level --level 3 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level3.yaml
  policies/seed0/level3: python -m levelk_sumo.cli train-level --level 3 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level3.yaml
  policies/seed0/level4: python -m levelk_sumo.cli train-level --level 5 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level5.yaml
  policies/seed0/level5: python -m levelk_sumo.cli train-level --level 5 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level5.yaml
  results/safety/safety_own_shield: python -m levelk_sumo.cli safety-own --shield-store experiments/shield/policies --episodes 2000 --workers 1 --readme-section safety_own_shield --update-readme
  section:safety_own_shield: python -m levelk_sumo.cli safety-own --shield-store experiments/shield/policies --episodes 2000 --workers 1 --readme-section safety_own_shield --update-readme
  results/safety/safety_causes_shield.json: python -m levelk_sumo.cli safety-causes --shield-store experiments/shield/policies --episodes 2000 --workers 1 --beside-unmasked experiments/shield/results/safety/safety_own_shield --readme-section safety_causes_shield --update-readme
  section:safety_causes_shield: python -m levelk_sumo.cli safety-causes --shield-store experiments/shield/policies --episodes 2000 --workers 1 --beside-unmasked experiments/shield/results/safety/safety_own_shield --readme-section safety_causes_shield --update-readme
  results/matrix: python -m levelk_sumo.cli evaluate --levels 1,3,5 --policy-store experiments/shield/policies --episodes 500 --set safety.mode=shield --workers 1 --no-progress --speedup-episodes 0 --out experiments/shield/results/matrix
  results/safety/comparison_shield.json: python -m levelk_sumo.cli safety-table --masked experiments/masked/results/matrix --shielded experiments/shield/results/matrix --shield-store experiments/shield/policies --readme-section safety_shield --update-readme
  section:safety_shield: python -m levelk_sumo.cli safety-table --masked experiments/masked/results/matrix --shielded experiments/shield/results/matrix --shield-store experiments/shield/policies --readme-section safety_shield --update-readme
  results/matrix_dense: python -m levelk_sumo.cli evaluate --levels 1,3,5 --policy-store experiments/shield/policies --episodes 500 --set safety.mode=shield --set 'scene.gap=[0.4,3.0]' --workers 1 --no-progress --speedup-episodes 0 --out experiments/shield/results/matrix_dense
  results/safety/comparison_shield_dense.json: python -m levelk_sumo.cli safety-table --unmasked experiments/masked/results/matrix_dense_unmasked --masked experiments/masked/results/matrix_dense --shielded experiments/shield/results/matrix_dense --shield-store experiments/shield/policies --readme-section safety_shield_dense --update-readme
  section:safety_shield_dense: python -m levelk_sumo.cli safety-table --unmasked experiments/masked/results/matrix_dense_unmasked --masked experiments/masked/results/matrix_dense --shielded experiments/shield/results/matrix_dense --shield-store experiments/shield/policies --readme-section safety_shield_dense --update-readme
  results/safety/safety_own_shield_bodies: python -m levelk_sumo.cli safety-own --shield-store experiments/shield/policies --episodes 2000 --workers 1 --set physics.brake_for_bodies=true --readme-section safety_own_shield_bodies --update-readme
  section:safety_own_shield_bodies: python -m levelk_sumo.cli safety-own --shield-store experiments/shield/policies --episodes 2000 --workers 1 --set physics.brake_for_bodies=true --readme-section safety_own_shield_bodies --update-readme
