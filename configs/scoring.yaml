# EPDMS scoring (hybridplan.scoring.config.ScoringConfig). Defaults follow ../shared/docs/epdms-spec.md;
# docs/scoring.md says where the project departs from it. Unknown keys are errors.
weights: {ep: 5.0, ttc: 5.0, lk: 2.0, hc: 2.0, ec: 2.0}
area:
  drivable_tolerance_m: 0.05        # corners this close to a lane count as on the road (lanelet seams)
  map_edge_extension_m: 100.0       # lanes cut by the edge of the mapped area continue straight this far (both ends)
collision:
  stopped_ego_speed_mps: 0.05
  stopped_agent_speed_mps: 0.05     # speed at the agent's first recorded step (nuPlan is_track_stopped)
  behind_angle_deg: 150.0           # from the ego's rear axle
  at_fault_score: 0.0               # vehicle, motorcycle, bicycle, pedestrian
  static_object_score: 0.5          # static objects and unknown types
  ignore_agents_overlapping_at_t0: true
ttc:
  deltas_s: [0.0, 0.3, 0.6, 0.9]
  last_step: 31
  ahead_angle_deg: 30.0             # from the ego's rear axle (nuPlan is_agent_ahead)
  min_speed_mps: 0.005
ddc: {window_steps: 11, full_score_below_m: 2.0, half_score_below_m: 6.0}
lights:
  yellow_stop_decel_mps2: 3.0       # t0 knowledge: yellow is red when the ego can stop before the line
  stop_line_at_end_m: 1.0           # a line at the governed lane's end: its successors are the light's area
ep: {min_normaliser_m: 5.0}
lk: {max_offset_m: 0.5, max_steps: 20}
history_comfort:
  lon_accel_min_mps2: -4.05
  lon_accel_max_mps2: 2.40
  lat_accel_mps2: 4.89
  jerk_mps3: 8.37
  lon_jerk_mps3: 4.13
  yaw_rate_radps: 0.95
  yaw_accel_radps2: 1.93
extended_comfort:
  accel_rms_mps2: 0.7
  jerk_rms_mps3: 0.5
  yaw_rate_rms_radps: 0.1
  yaw_accel_rms_radps2: 0.1
  overlap_states: 36
reference:                          # PDM-Closed-like proposals (EP normaliser, pdm_closed planner)
  lateral_offsets_m: [0.0, -1.0, 1.0]
  speed_fractions: [0.2, 0.4, 0.6, 0.8, 1.0]
  idm: {min_gap_m: 1.0, headway_s: 1.5, accel_max_mps2: 1.5, decel_mps2: 3.0, exponent: 4.0}
  lead_lateral_margin_m: 0.0
route:
  command_route_min_length_m: 150.0
  fallback_length_m: 150.0
forecast:                           # rank mode only (eval uses recorded futures)
  kind: lane_following              # lane_following | constant_velocity
  min_speed_mps: 0.5                # slower agents keep constant velocity
  max_heading_diff_rad: 0.6         # lane direction vs agent heading to follow the lane
  offset_decay_time_s: null         # lateral offset to the centerline: null keeps it
  accel_gain: 1.0                   # fraction of the observed acceleration kept along the lane (0: t0 speed)
  accel_time_s: 2.0                 #   for this long, then the speed reached
  accel_limits_mps2: [-6.0, 0.0]    #   clipped to these bounds: braking only (val: docs/RESULTS.md)
robust:                             # rank mode only: NC and TTC are the worst over each agent's kept futures
  enabled: true                     # false: each agent's most likely future alone
  min_probability: 0.1              # forecast modes at least this likely (and each agent's most likely one)
  brake_lead:                       # and a moving vehicle ahead on the route braking to a stop
    enabled: true
    decel_mps2: 3.0                 # its most likely path re-timed to this deceleration
    min_speed_mps: 1.0              # vehicles faster than this at t0
    max_lateral_offset_m: 2.5       # centre this close to the route centerline
    max_heading_diff_rad: 0.8       # heading this close to the route direction
    trigger: junction_or_queue      # only if its path enters a junction or runs into something standing; or always
  accelerating:                     # and a vehicle crossing or oncoming the route accelerating (the planner's ranking has it on)
    enabled: false
    min_observed_mps2: -0.5         # vehicles not seen braking harder than this at t0
    min_mps2: 0.5                   # the observed acceleration clipped to [min, max], kept for time_s along the lanes
    max_mps2: 2.0
    time_s: 4.0
    min_heading_diff_rad: 0.8       # heading this far from the route direction at their projection (not following)
  follower:                         # and a vehicle standing right behind the ego moving off (the planner's ranking has it on)
    enabled: false
    max_ego_speed_mps: 0.1          # while the ego stands at t0 (standing still then stays a plan that passes):
    max_speed_mps: 0.1              # vehicles at most this fast at t0,
    max_behind_m: 12.0              # centre at most this far behind the ego's centre along its heading,
    max_lateral_m: 1.5              # this close to its line
    max_heading_diff_rad: 0.5       # and heading this close to its heading
    accel_mps2: 1.0                 # move off at this acceleration, straight along their heading,
    start_s: 0.5                    # from this time after t0
crossing:                           # rank mode only: post-encroachment time against crossing agents (where the planner ranks by it)
  min_angle_rad: 0.5                # headings this far apart at the conflict: crossing or merging, not following
  min_agent_speed_mps: 0.5          # slower agents are left to NC
entering:                           # rank mode only: one hypothetical car entering each live entry lane at t0 (scoring/entering.py)
  speed_mps: 8.8                    # along its lane: the 85th percentile of cars entering SinD's map (train)
  length_m: 4.6
  width_m: 1.9
  skip_red: true                    # none on an entry lane whose light, or a successor's, is red or yellow at t0
sim:
  dt_s: 0.1
  tracker: lqr                      # lqr (the spec's) | replay (diagnostic: the plan untracked)
  lqr:
    q_longitudinal: 10.0
    r_longitudinal: 1.0
    q_lateral: [1.0, 10.0, 0.0]
    r_lateral: 1.0
    horizon_steps: 10
    jerk_penalty: 1.0e-4
    curvature_rate_penalty: 1.0e-2
    stopping_speed_mps: 0.2
    stopping_gain: 0.5
  vehicle:
    wheelbase_per_length: 0.597     # NAVSIM's Pacifica 3.089 / 5.176
    rear_axle_to_center_per_length: 0.282   # 1.461 / 5.176
    accel_time_constant_s: 0.2
    steering_time_constant_s: 0.05
    max_steering_rad: 1.0471975511965976   # 60 deg
