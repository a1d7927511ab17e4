# The command lines that produce this experiment's files, run from the repository root, in this order.
# Levels 1, 3 and 5 are trained (into a scratch store, then copied here; see README.md).
# `python -m levelk_sumo.cli experiment shield` runs them.  outputs: file or folder (relative to the experiment) -> command.
notes:
  about: 'Merging levels 1, 3 and 5 trained with the fail-safe shield (safety.mode: shield), to be compared with the unmasked and masked levels. Levels 1, 3 and 5 trained.'
outputs:
  policies/seed0/level1: python -m levelk_sumo.cli train-level --level 1 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level1.yaml
  policies/seed0/level2: python -m levelk_sumo.cli train-level --level 3 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level3.yaml
  policies/seed0/level3: python -m levelk_sumo.cli train-level --level 3 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level3.yaml
  policies/seed0/level4: python -m levelk_sumo.cli train-level --level 5 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level5.yaml
  policies/seed0/level5: python -m levelk_sumo.cli train-level --level 5 --store experiments/shield/policies --runs runs/shield --config experiments/shield/train/level5.yaml
