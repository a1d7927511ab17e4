level: 5
total_timesteps: 600000
n_envs: 2
seed: 2
eval_every: 25000
eval_episodes: 60
eval_n_cars: 50
eval_seed: 1000000
checkpoint_every: 50000
warm_start: true
train_end_at_success: false
progress_bar: true
ship: best
ship_candidates: 5
select_episodes: 300
select_seed: 1500000
agent:
  learning_rate: 0.00025
  learning_rate_final: 2.5e-05
  gamma: 0.95
  batch_size: 32
  buffer_size: 400000
  learning_starts: 5000
  train_freq: 4
  gradient_steps: 1
  n_steps: 3
  target_update_interval: 5000
  exploration_fraction: 0.3
  exploration_initial_eps: 0.3
  exploration_final_eps: 0.01
  max_grad_norm: 10.0
  double_q: true
  prioritized_replay: true
  dueling: true
  per_alpha: 0.6
  per_beta0: 0.4
  overlap_updates: false
  slot_hidden:
  - 32
  - 32
  ego_hidden:
  - 32
  extractor_out: 64
  net_arch:
  - 64
  safety: none
env:
  scene:
    n_cars:
    - 10
    - 50
    gap:
    - 1.0
    - 6.0
    v0:
    - 1.0
    - 2.0
    lateral_offset:
    - -0.75
    - 0.75
    heading:
    - -0.1
    - 0.1
    ego_gap_to_blocked:
    - 5.0
    - 40.0
    blocked_x: 350.0
    top_lane_ahead: 20.0
    merging_lane: 0
    target_lane: 1
  task:
    task: merge
    success_hold_time: 5.0
    timeout: 40.0
    collision_reward: -1.0
    speed_deviation_weight: 0.001
    desired_speed: 5.0
    top_lane_reward_merge: 0.01
    top_lane_reward_keep: 0.0
    passing_reward: 1.0
    keep_lane_start_offset:
    - -30.0
    - 0.0
    end_at_success: true
  vehicle:
    length: 4.0
    width: 1.8
    wheelbase: 2.5
    max_steering: 0.5
    max_steering_rate: 0.4
    max_lane_change_heading: 0.4
    settle_factor: 0.3
    kp_lat: 3.0
    kd_lat: 3.0
    max_brake: 8.0
  driver_set: paper
  driver:
    eta_percept:
    - -0.15
    - 0.15
    cooperation:
    - 0.0
    - 1.0
    delta:
    - 3.5
    - 4.5
    time_headway:
    - 3.5
    - 4.5
    s_min:
    - 1.0
    - 2.0
    a_max:
    - 2.5
    - 3.5
    d_cmf:
    - 1.5
    - 2.5
    v_des:
    - 2.0
    - 5.0
  mobil:
    politeness: 0.35
    safe_braking: 2.0
    advantage_threshold: 0.1
    lanes_keep_roles: true
  ego_idm:
    delta: 4.0
    time_headway: 1.5
    s_min: 1.5
    a_max: 3.0
    d_cmf: 2.0
    intrusion_margin: 0.0
  observation:
    n_slots: 8
    radius: 30.0
    lane_reach: 1
    position_scale: 30.0
    lateral_scale: 3.0
    speed_scale: 5.0
    blocked_distance_scale: 50.0
  population:
    bottom_levels:
    - 0
    top_levels:
    - 0
  ego_driver: agent
  action_speeds:
  - 0.0
  - 3.0
  - 5.0
  sim_step: 0.1
  decision_period: 5
  scenario: merge
  yield_redraw_each_step: true
  learned_after_passing: cruise
  traffic: sumo
  background_collisions: pass
  sumo:
    lateral_resolution: 0.75
    partial_intrusions: ghost
  safety:
    mode: none
    horizon: 2.0
    margin_long: 0.25
    margin_lat: 0.15
    neighbour_brake: 8.0
    neighbour_accel: 0.0
    follower_brake: 2.0
    follower_reaction: 0.1
    end_intrusion: 0.3
    neighbour_front: constant
    fallback: latest_contact
    continuation: stay
  physics:
    reference_point: rear_axle
    spawn_clearance: 0.3
    lateral_guard: true
    lateral_guard_horizon: 1.5
    brake_for_bodies: true
    collision_geometry: footprint
