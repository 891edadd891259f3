# HybridPlanner (hybridplan.planner.PlannerConfig). Paths are relative to the project root.
model:                      # AnchDrive proposals; off -> PDM-Closed proposals
  enabled: true
  checkpoint: checkpoints/anchdrive.pt
  denoising_steps: 1        # one DDIM step from the hybrid anchors: on val as good as 2 (+0.09 ± 0.12 EPDMS) for one decoder pass less; null = the checkpoint's (2)
  device: cpu
  seed: 0
  torch_threads: 1          # process-wide intra-op threads for inference (null = torch's choice)
  trace: true               # TorchScript traces per input shape: the same outputs, about half the CPU time (false: eager)
proposals:
  include_pdm: true         # rank the 15 PDM-Closed proposals beside the model's 20 candidates
  brake_decel_mps2: 3.0     # the always-present "brake in lane along the current heading" candidate, at least:
  brake_max_decel_mps2: 8.0 #   an ego braking harder at t0 keeps its deceleration, up to this
  previous_plan: true       # where the caller passes the plan from 0.5 s earlier, rank it advanced one step, and
  previous_blend_s: [1.5, 2.0, 2.5, 3.0, 4.0]  #   its simulated motion driven from the current state, the t0 difference
                            #   fading over each of these times (EC; val: docs/RESULTS.md)
plausibility:               # implausible plans rank last, whatever their scores
  max_backward_m: 1.0       #   a pose this far behind the t0 position along the t0 heading
  max_heading_step_rad: 1.5 #   a heading change this large between poses 0.5 s apart (a flip)
  max_reverse_step_m: 0.5   #   a 0.5 s step this far backwards along the pose's own heading
scorer:                     # EPDMS ranking in rank mode (t0 forecasts, route from the command)
  enabled: true
  config: configs/scoring.yaml
  robust:                   # the rank-mode robust rule, merged over the scoring config's robust block (null: that block, as PDM-Closed)
    enabled: true
    brake_lead: {enabled: false}     # no braking lead (val: docs/RESULTS.md)
    accelerating: {enabled: true}    # a vehicle crossing or oncoming the route may accelerate (val: docs/RESULTS.md)
    follower: {enabled: true}        # a vehicle standing right behind the ego may move off (val, train: docs/RESULTS.md)
  robust_model_candidates: false   # the robust rule for the model's candidates only (val: no gain, docs/RESULTS.md)
ranking:                    # r = prod(gates) * sum(w_m m) / sum(w_m) + confidence * model score
  EP: 5.0
  TTC: 5.0
  LK: 2.0
  HC: 2.0
  EC: 2.0
  confidence: 0.0           # weight of the model score (0.02 cost 1.0 EPDMS on 200 test samples; see docs/RESULTS.md)
  use_previous_plan: true   # rank EC against the plan from 0.5 s earlier when the caller passes it
  gates: [NC, DAC, DDC, TLC]  # metric names (upper case); at least one of EP..EC must be > 0
  crossing:                 # r *= 1 - weight * clip(1 - PET / horizon_s, 0, 1): PET = how soon the ego reaches a
    weight: 0.3             #   crossing agent's forecast path after it (rank scorer, scoring.yaml crossing; 0 = off)
    horizon_s: 2.0          #   (val: docs/RESULTS.md)
  entering:                 # the same factor for the PET against cars that may enter the map at its entry lanes
    weight: 0.3             #   (rank scorer, scoring.yaml entering; lanes where road users were seen entering; 0 = off)
    horizon_s: 2.0          #   (val: docs/RESULTS.md)
learned:                    # what the model knows, in the ranking (issue #12)
  forecasts: false          #   rank NC/TTC against the model's agent forecasts instead of the rule's (val: docs/RESULTS.md)
  # learned sub-scores: u = rule^(1 - blend) * learned^blend
  blend: {NC: 0.5, TTC: 0.5}  # per metric (NC, DAC, DDC, TLC, EP, TTC, LK, HC); unnamed: the rule alone (val: docs/RESULTS.md)
smoother:                   # OSQP comfort smoother on the winner
  enabled: true
  config: configs/solver.yaml
  recheck: true             # score the smoothed plan again; keep the raw winner if it got worse:
  recheck_tolerance: 0.02   #   a gate lost, or the ranking score down by more than this
  skip_comfortable: true    # a raw winner that passes rank-mode HC and EC is output as it is (val: level, docs/RESULTS.md)
fallback:
  pdm_closed: true
