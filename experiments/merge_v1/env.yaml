# Merge-v1's env (levelk_sumo.config.ENV_VERSIONS[1], docs/model.md section 13) as an EnvConfig file, for the
# evaluation commands' --config: physical traffic inside SUMO's traffic. tests/training/test_experiments.py
# checks that it is Merge-v1's and the same env as train.yaml's.
traffic: sumo
physics:
  reference_point: rear_axle
  spawn_clearance: 0.3
  lateral_guard: true
  brake_for_bodies: true
  collision_geometry: footprint
