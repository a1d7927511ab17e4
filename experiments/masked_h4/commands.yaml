# The command lines that produced this experiment's files, as they were run from the repository root.
# Recorded by the commands themselves (levelk_sumo/experiments.py); `python -m levelk_sumo.cli experiment
# masked_h4` runs them again in this order.  outputs: file or folder (relative to the experiment) -> command.
notes:
  about: Merging level 1 trained with the action mask over twice the horizon (safety.horizon=4.0).
outputs:
  policies/seed0/level1: python -m levelk_sumo.cli train-level --level 1 --store experiments/masked_h4/policies --runs runs/masked_h4 --config experiments/masked/train/level1.yaml --set env.safety.horizon=4.0
  results/safety/safety_own_h4: python -m levelk_sumo.cli safety-own --policy-store experiments/masked_h4/policies --set safety.horizon=4.0 --readme-section safety_own_h4 --update-readme
  results/safety/safety_causes_trained_h4.json: python -m levelk_sumo.cli safety-causes --episodes 500 --seed 2000000 --policy-store experiments/masked_h4/policies --set safety.horizon=4.0 --readme-section safety_causes_trained_h4 --update-readme
  results/safety/safety_causes_trained_h4_idm.json: python -m levelk_sumo.cli safety-causes --episodes 500 --seed 2000000 --policy-store experiments/masked_h4/policies --set safety.horizon=4.0 --set safety.neighbour_front=idm --readme-section safety_causes_trained_h4_idm --update-readme
  results/safety/safety_causes_trained_h4_idm_any.json: python -m levelk_sumo.cli safety-causes --episodes 500 --seed 2000000 --policy-store experiments/masked_h4/policies --set safety.horizon=4.0 --set safety.neighbour_front=idm --set safety.continuation=any --readme-section safety_causes_trained_h4_idm_any --update-readme
  policies_idm_any/seed0/level1: python -m levelk_sumo.cli train-level --level 1 --store experiments/masked_h4/policies_idm_any --runs runs/masked_h4_idm_any --config experiments/masked/train/level1.yaml --set env.safety.horizon=4.0 --set env.safety.neighbour_front=idm --set env.safety.continuation=any
  results/safety/safety_own_h4_idm_any: python -m levelk_sumo.cli safety-own --policy-store experiments/masked_h4/policies_idm_any --set safety.horizon=4.0 --set safety.neighbour_front=idm --set safety.continuation=any --workers 1 --update-readme --readme-section safety_own_h4_idm_any
  section:safety_own_h4_idm_any: python -m levelk_sumo.cli safety-own --policy-store experiments/masked_h4/policies_idm_any --set safety.horizon=4.0 --set safety.neighbour_front=idm --set safety.continuation=any --workers 1 --update-readme --readme-section safety_own_h4_idm_any
