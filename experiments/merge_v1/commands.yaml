# The commands that produced this experiment's results, as they were run (from the repository root).
train:
  # levels 1-5 in order for each training seed (a trained level is skipped, an interrupted one resumes)
  - python -m levelk_sumo.cli curriculum --max-level 5 --seeds 0 --config experiments/merge_v1/train.yaml --store experiments/merge_v1/policies --runs runs/merge_v1
