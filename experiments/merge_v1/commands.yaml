# The command lines that produced this experiment's files, as they were run from the repository root.
# Recorded by the commands themselves (levelk_sumo/experiments.py); `python -m levelk_sumo.cli experiment
# merge_v1` runs them again in this order.  outputs: file or folder (relative to the experiment) -> command.
notes:
  about: 'Merge-v1: physical traffic (rear-axle reference, spawn clearance, lateral guard, braking for bodies, one footprint geometry) and the curriculum inside SUMO''s traffic.'
  training: 'each training seed''s curriculum runs from a fixed git worktree into scratch store and runs folders (one process per seed: --seeds 0, --seeds 1, ...); finished levels are copied into experiments/merge_v1/policies/seed<s>/level<k>'
outputs:
  policies: python -m levelk_sumo.cli curriculum --max-level 5 --seeds 0,1,2 --config experiments/merge_v1/train.yaml --store experiments/merge_v1/policies --runs runs/merge_v1
  results/v0_paper_contacts: python -m levelk_sumo.cli evaluate --levels 1 --env-levels 0,5 --episodes 500 --workers 1 --no-progress --no-plots --speedup-episodes 0 --out experiments/merge_v1/results/v0_paper_contacts
  section:contacts_v0_paper: python -m levelk_sumo.cli contact-causes experiments/merge_v1/results/v0_paper_contacts --update-readme --readme-section contacts_v0_paper
  results/v0_paper_contacts_bodies: python -m levelk_sumo.cli evaluate --levels 1 --env-levels 0,5 --episodes 500 --workers 1 --no-progress --no-plots --speedup-episodes 0 --set physics.brake_for_bodies=true --out experiments/merge_v1/results/v0_paper_contacts_bodies
  section:contacts_v0_paper_bodies: python -m levelk_sumo.cli contact-causes experiments/merge_v1/results/v0_paper_contacts_bodies --update-readme --readme-section contacts_v0_paper_bodies
  results/seeds_v1/level1.seed0.json: python -m levelk_sumo.cli evaluate-level --level 1 --seeds 0,1,2 --config experiments/merge_v1/env.yaml --store experiments/merge_v1/policies --episodes 500 --workers 1 --no-progress --readme-section seeds_v1 --update-readme
  results/seeds_v1/level1.seed1.json: python -m levelk_sumo.cli evaluate-level --level 1 --seeds 0,1,2 --config experiments/merge_v1/env.yaml --store experiments/merge_v1/policies --episodes 500 --workers 1 --no-progress --readme-section seeds_v1 --update-readme
  results/seeds_v1/level1.seed2.json: python -m levelk_sumo.cli evaluate-level --level 1 --seeds 0,1,2 --config experiments/merge_v1/env.yaml --store experiments/merge_v1/policies --episodes 500 --workers 1 --no-progress --readme-section seeds_v1 --update-readme
  results/seeds_v1/level1.json: python -m levelk_sumo.cli evaluate-level --level 1 --seeds 0,1,2 --config experiments/merge_v1/env.yaml --store experiments/merge_v1/policies --episodes 500 --workers 1 --no-progress --readme-section seeds_v1 --update-readme
  section:seeds_v1: python -m levelk_sumo.cli evaluate-level --level 1 --seeds 0,1,2 --config experiments/merge_v1/env.yaml --store experiments/merge_v1/policies --episodes 500 --workers 1 --no-progress --readme-section seeds_v1 --update-readme
