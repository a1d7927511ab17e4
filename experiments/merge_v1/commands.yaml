# The commands that produced this experiment's results, as they were run (from the repository root).
train:
  # levels 1-5 in order for each training seed (a trained level is skipped, an interrupted one resumes);
  # run from a fixed worktree with scratch store and runs folders, the finished levels then copied into
  # experiments/merge_v1/policies/seed<s>/level<k>
  - python -m levelk_sumo.cli curriculum --max-level 5 --seeds 0 --config experiments/merge_v1/train.yaml --store /work/store_v1 --runs /work/runs/merge_v1
results:
  # v0 paper traffic, level 1 in environments 0 and 5, contacts by cause (docs/traffic.md)
  v0_paper_contacts:
    - python -m levelk_sumo.cli evaluate --levels 1 --env-levels 0,5 --episodes 500 --workers 1 --no-progress --no-plots --speedup-episodes 0 --out experiments/merge_v1/results/v0_paper_contacts
    - python -m levelk_sumo.cli contact-causes experiments/merge_v1/results/v0_paper_contacts --update-readme --readme-section contacts_v0_paper
  # the same with every car braking for bodies in its path (issue 23 item 5)
  v0_paper_contacts_bodies:
    - python -m levelk_sumo.cli evaluate --levels 1 --env-levels 0,5 --episodes 500 --workers 1 --no-progress --no-plots --speedup-episodes 0 --set physics.brake_for_bodies=true --out experiments/merge_v1/results/v0_paper_contacts_bodies
    - python -m levelk_sumo.cli contact-causes experiments/merge_v1/results/v0_paper_contacts_bodies --update-readme --readme-section contacts_v0_paper_bodies
