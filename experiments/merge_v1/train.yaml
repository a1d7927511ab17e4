# The curriculum inside Merge-v1: physical traffic in SUMO's traffic (levelk_sumo.config.ENV_VERSIONS[1],
# docs/model.md section 13). Read on top of configs/train/level<k>.yaml, so every level keeps the
# shipped run's budget and hyper-parameters; only the env differs. tests/training/test_experiments.py
# checks that this env is Merge-v1's.
env:
  traffic: sumo
  physics:
    reference_point: rear_axle
    spawn_clearance: 0.3
    lateral_guard: true
    brake_for_bodies: true
    collision_geometry: footprint
