# Dataset sampling (hybridplan.data.config.DataConfig). Times in seconds, distances in metres.
stride_s: 1.0                 # spacing of t0 along each ego track
ego_types: [car, truck, bus]  # recorded obstacles that may serve as the ego
agent_radius_m: 80.0          # agents kept around the ego at t0
map_radius_m: 120.0           # lanelets kept around the ego at t0
route_min_length_m: 150.0     # the route is extended along successors to at least this length
require_previous: true        # t0 grid starts 0.5 s late so the previous sample (EC) always exists
default_speed_limit_mps: 13.9 # where a file has no speed-limit sign (50 km/h)
speed_limit_by_map_prefix_mps:
  USA_US101: 29.1             # US-101 posted limit, 65 mph; the NGSIM files carry no signs
command:                      # LEFT/RIGHT when the route turns by more than turn_heading_rad
  lookahead_m: 40.0           #   within lookahead_m ahead of the ego
  turn_heading_rad: 0.5
  min_route_ahead_m: 10.0     # less route ahead than this: UNKNOWN
splits: {train: 0.7, val: 0.15, test: 0.15}   # by map (SinD: by recording), balanced within each prefix
families:                     # family → map-name prefixes (tables per family; unlisted prefixes: other)
  ngsim_highway: [USA_US101]
  ngsim_urban: [USA_Lanker, USA_Peach]
  sumo: [CHN_Sha, DEU_Muc]
  sind: [CHN_SIND]
min_ego_travel_m: {sind: 1.0} # per family: drop samples whose ego gets < this far in its 5.5 s window (parked)
entry_match_m: 10.0           # a road user first recorded this close to an entry lane's start entered the map there
join_windows: true            # join consecutive windows <recording>_<start>_T-<end> into one record
