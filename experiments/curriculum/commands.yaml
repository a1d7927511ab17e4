# The command lines that produced this experiment's files, as they were run from the repository root.
# Recorded by the commands themselves (levelk_sumo/experiments.py); `python -m levelk_sumo.cli experiment
# curriculum` runs them again in this order.  outputs: file or folder (relative to the experiment) -> command.
notes:
  about: 'The shipped curriculum: levels 1-5 in paper traffic (Merge-v0), training seeds 0, 1, 2. Its store ships in the wheel.'
  training: each level trained against the levels below it in the same seed's store; seed 0 first, then seeds 1 and 2
outputs:
  policies: python -m levelk_sumo.cli curriculum --max-level 5 --seeds 0,1,2 --store experiments/curriculum/policies
  results/baseline_level0.json: python -m levelk_sumo.cli baseline --episodes 500 --out experiments/curriculum/results/baseline_level0.json --update-readme
  results/baseline_level0.config.yaml: python -m levelk_sumo.cli baseline --episodes 500 --out experiments/curriculum/results/baseline_level0.json --update-readme
  policies/seed0/level1/evaluation.json: python -m levelk_sumo.cli evaluate-level --level 1 --episodes 2000 --update-readme
  policies/seed0/level2/evaluation.json: python -m levelk_sumo.cli evaluate-level --level 2 --episodes 500 --update-readme
  policies/seed0/level3/evaluation.json: python -m levelk_sumo.cli evaluate-level --level 3 --episodes 500 --update-readme
  policies/seed0/level4/evaluation.json: python -m levelk_sumo.cli evaluate-level --level 4 --episodes 500 --update-readme
  policies/seed0/level5/evaluation.json: python -m levelk_sumo.cli evaluate-level --level 5 --episodes 500 --update-readme
  results/seeds/level1.json: python -m levelk_sumo.cli evaluate-level --level 1 --episodes 500 --seeds all --update-readme
  results/evaluate_level/level1-7dbe1d1e.json: python -m levelk_sumo.cli evaluate-level --level 1 --episodes 500 --seeds all --update-readme
  results/seeds/level2.json: python -m levelk_sumo.cli evaluate-level --level 2 --episodes 500 --seeds all --update-readme
  results/seeds/level3.json: python -m levelk_sumo.cli evaluate-level --level 3 --episodes 500 --seeds all --update-readme
  results/seeds/level4.json: python -m levelk_sumo.cli evaluate-level --level 4 --episodes 500 --seeds all --update-readme
  results/seeds/level5.json: python -m levelk_sumo.cli evaluate-level --level 5 --episodes 500 --seeds all --update-readme
  results/matrix: python -m levelk_sumo.cli evaluate --episodes 500 --update-readme
  results/matrix_seeds: python -m levelk_sumo.cli evaluate --episodes 500 --seeds all --update-readme
  results/evaluate_level/level2-53fda054.json: python -m levelk_sumo.cli evaluate-level --level 2 --episodes 500 --set learned_after_passing=policy --out experiments/curriculum/results/evaluate_level/level2-53fda054.json
  results/headroom_level1.json: python -m levelk_sumo.cli headroom --level 1 --episodes 200 --rollouts 60 --update-readme
  results/headroom_level3.json: python -m levelk_sumo.cli headroom --level 3 --episodes 200 --rollouts 60 --update-readme
  results/headroom_level5.json: python -m levelk_sumo.cli headroom --level 5 --episodes 200 --rollouts 60 --update-readme
  section:claims: python -m levelk_sumo.cli claims --update-readme
  section:matrix_seeds: python -m levelk_sumo.cli evaluate --episodes 500 --seeds all --update-readme
