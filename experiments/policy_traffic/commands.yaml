# The command lines that produced this experiment's files, as they were run from the repository root.
# Recorded by the commands themselves (levelk_sumo/experiments.py); `python -m levelk_sumo.cli experiment
# policy_traffic` runs them again in this order.  outputs: file or folder (relative to the experiment) -> command.
notes:
  about: The shipped levels with learned cars that keep driving by their policy past the blocked car (learned_after_passing=policy).
outputs:
  results/matrix: python -m levelk_sumo.cli evaluate --episodes 500 --set learned_after_passing=policy --out experiments/policy_traffic/results/matrix
  section:claims_policy_traffic: python -m levelk_sumo.cli claims --matrix experiments/policy_traffic/results/matrix/matrix.json --readme-section claims_policy_traffic --update-readme
