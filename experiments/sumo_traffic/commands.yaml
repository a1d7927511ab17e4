# The command lines that produced this experiment's files, as they were run from the repository root.
# Recorded by the commands themselves (levelk_sumo/experiments.py); `python -m levelk_sumo.cli experiment
# sumo_traffic` runs them again in this order.  outputs: file or folder (relative to the experiment) -> command.
notes:
  about: 'SUMO''s own traffic (traffic: sumo): level 1 trained in it, the shipped levels evaluated in it, and SUMO''s lateral resolution.'
outputs:
  policies/seed0/level1: python -m levelk_sumo.cli train-level --level 1 --config experiments/sumo_traffic/train.yaml --store experiments/sumo_traffic/policies --runs runs/sumo_traffic
  results/matrix: python -m levelk_sumo.cli evaluate --episodes 500 --set traffic=sumo --out experiments/sumo_traffic/results/matrix
  section:claims_sumo_traffic: python -m levelk_sumo.cli claims --matrix experiments/sumo_traffic/results/matrix/matrix.json --readme-section claims_sumo_traffic --update-readme
  results/traffic_table_level1: python -m levelk_sumo.cli traffic-table --level 1 --episodes 500 --update-readme
  results/lateral_resolution.json: python -m levelk_sumo.cli lateral-resolution --update-readme
