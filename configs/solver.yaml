# Settings of the `solvers` package (see docs/solvers.md). Read with
# `solvers.SolverConfig.from_yaml(path)`; unknown keys and bad values are errors.
# The defaults of `solvers.config` are these same values (a test checks it).

smoother:                     # solvers.KinematicSmoother
  dt_s: 0.1                   # QP time step; 41 samples over the horizon
  horizon_s: 4.0
  w_ref: 1.0                  # weight of sum |p - p_ref|^2 (m^2)
  w_acc: 0.02                 # weight of sum |a|^2 ((m/s^2)^2)
  w_jerk: 0.001               # weight of sum |(a_k+1 - a_k)/dt|^2 ((m/s^3)^2)
  corridor_lon_m: 1.5         # soft corridor half-length along the base heading
  corridor_lat_m: 1.0         # soft corridor half-width across it
  comfort_margin: 0.8         # fraction of each EPDMS comfort bound (from configs/scoring.yaml) the rows use
  comfort_weight: 1.0e+5      # rho of the comfort rows' penalty rho/2 w^2 (w: violation / bound)
  corridor_weight: 10.0       # rho of the corridor rows' (comfort wins where both cannot hold)
  base_smoothing: 10.0        # the first pass's base minimises the cost with w_acc, w_jerk x this (fewer second passes)
  heading_speed_floor_mps: 1.0  # below about this speed the heading leans on the reference
  max_slip: 0.3               # lateral speed across the base heading per unit forward speed (soft)
  max_passes: 15              # later passes (relinearised, rows tightened) only if the exact comfort check fails
  tighten: 0.9                # a failing row's bound is scaled by tighten x bound / value
  closed_form: true           # a pass whose unconstrained optimum meets every row takes it (exact) without a solver
  backend: osqp               # osqp | daqp (direct, persistent, warm) | clarabel | proxqp | piqp | qpsolvers:NAME (osqp, clarabel, proxqp, piqp, daqp)
  backend_eps: 1.0e-7         # absolute tolerance given to the qpsolvers back ends
  osqp:
    eps_abs: 1.0e-2            # rows are fractions of their bound; the margin is 20 %
    eps_rel: 1.0e-2
    max_iter: 4000
    polishing: false          # polishing factorises a reduced system every call
    warm_starting: true
    adaptive_rho: true        # refactorises only when OSQP changes rho; fixed rho: 2.5x the iterations
    adaptive_rho_interval: 0
    check_termination: 10
    scaling: 10
    rho: 0.1
  daqp:
    primal_tol: 1.0e-6
    iter_limit: 1000

refiner:                      # solvers.BicycleRefiner (CasADi Opti + IPOPT)
  dt_s: 0.1
  steps: 40
  wheelbase_m: 2.8
  max_steer_rad: 0.6
  max_steer_rate_radps: 0.6
  accel_min_mps2: -3.2
  accel_max_mps2: 1.9
  max_jerk_mps3: 3.3
  w_pos: 10.0
  w_heading: 1.0
  w_accel: 0.1
  w_steer: 0.1
  w_jerk: 0.1
  w_steer_rate: 1.0
  max_iter: 200
  tol: 1.0e-6
  warm_start: true
