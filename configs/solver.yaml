# Settings of the `solvers` package (see docs/solvers.md). Read with
# `solvers.SolverConfig.from_yaml(path)`; unknown keys and bad values are errors.
# The defaults of `solvers.config` are these same values (a test checks it).

smoother:                     # solvers.KinematicSmoother
  dt_s: 0.1                   # QP time step; 41 samples over the horizon
  horizon_s: 4.0
  w_ref: 1.0                  # weight of sum |p - p_ref|^2 (m^2)
  w_acc: 0.02                 # weight of sum |a|^2 ((m/s^2)^2)
  w_jerk: 0.001               # weight of sum |(a_k+1 - a_k)/dt|^2 ((m/s^3)^2)
  corridor_lon_m: 1.5         # corridor half-length along the reference heading
  corridor_lat_m: 1.0         # corridor half-width across it
  comfort_margin: 0.8         # fraction of each EPDMS comfort bound the QP may use
  heading_speed_floor_mps: 1.0  # below about this speed the heading leans on the reference
  max_passes: 3               # extra passes (strict rows, relinearised) only if the comfort check fails
  backend: osqp               # osqp (direct, persistent, warm) | clarabel | proxqp | piqp | qpsolvers:osqp
  fallback_backend: clarabel  # re-solves a pass OSQP ends at max_iter or off a hard row (none: keep OSQP's)
  backend_eps: 1.0e-7         # absolute tolerance given to the qpsolvers back ends
  hard_tol: 1.0e-4            # initial-state/corridor/no-reversing violation above which the fallback re-solves
  osqp:
    eps_abs: 1.0e-3
    eps_rel: 1.0e-3
    max_iter: 1000              # then the fallback back end takes over
    polishing: true
    warm_starting: true
    adaptive_rho: true
    adaptive_rho_interval: 0  # 0: OSQP picks it from the set-up time
    check_termination: 5
    scaling: 10
    rho: 0.1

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
