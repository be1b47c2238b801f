# Actor selection, goal paths and labels, shared by every dataset (metres, radians).
_target_: ptnet.data.samples.config.SampleConfig
actor_types: [vehicle]   # add bus, ... to predict other vehicle types
min_motion: 2.0        # m over the window; below it the actor is parked
max_step_speed: 70.0   # m/s between two steps of the window; faster is a teleport jump, dropped
# Who the metrics score (src/ptnet/data/samples/population.py), chosen from the history alone:
# moving (the town, sensor logs: every actor of actor_types observed now and not standing by its
# history; short or jumping histories get fallbacks), predict (every track the dataset asks to
# predict: nuScenes), focal (AV2: the focal track, and focal + scored as a second population)
population: moving
stationary_speed: 0.5  # m/s; slower now and within min_motion over the history: standing
# Labels (rule in src/ptnet/data/samples/labels.py; thresholds from `python -m ptnet.tasks.calibrate`):
match_allowance: 0.75  # m; lane corridor (largest distance of a future from a fitting own-lane
                       # path) = the path's lane width / 2 + this: 2.5 m on a 3.5 m lane
match_heading: 0.6     # rad, largest heading difference from a fitting path
lane_change_end_distance: 1.5  # m, largest end offset from a fitting lane-change path (on lanes
                               # wider than 4.5 m: match_allowance inside the lane's edge)
match_margin: 0.5      # m, labels: fitting paths whose end offset is within this of the best
off_map_margin: 2.25   # m, a future point this far outside every lane area and drivable area has
                       # left the map (4 m from the centreline of a 3.5 m lane)
default_lane_width: 3.5  # m, goal_lane_width of the map-free path, padding, lanes of unknown width
goal_feature_stride: 5
scene_lane_radius: 60.0
drop_infeasible_ground_truth: false  # true: drop windows whose ground truth breaks the limits
# Interaction: per goal path, the nearest other actor ahead at the current step (gap, its speed
# and acceleration along the path, has-leader) and its junction conflict area where the map marks
# intersection lanes (distance to it, has-area, time until another actor enters it, has-conflict;
# src/ptnet/data/samples/interaction.py). false: the paper's inputs (actor, past, map), the
# default so its tables reproduce.
interaction: false
leader_reach: 60.0     # m along a path within which an actor ahead (or a conflict area) counts
leader_lateral: 1.5    # m, largest distance of that actor from the path
conflict_horizon: 3.0  # s of constant-velocity motion within which an actor entering the area counts
conflict_radius: 2.0   # m from the path's centerline within the area that count as in it
# Scene context (src/ptnet/data/samples/scene.py): per actor, the other actors' histories and the
# lane pieces within scene_lane_radius, in its frame, for the scene encoder (model/encoder=scene
# turns it on). false: the samples hold no scene fields.
scene:
  _target_: ptnet.data.samples.scene.SceneConfig
  enabled: false
  agent_radius: 50.0       # m: a neighbour whose last observed position is this close counts
  max_agents: 16           # the nearest neighbours kept
  max_lanes: 32            # the nearest lane pieces kept
  lane_piece_length: 20.0  # m: lane centrelines are cut into pieces at most this long
  lane_points: 10          # points per piece
paths:
  _target_: ptnet.data.path_config.PathConfig
  search_radius: 0.25  # m from a lane's area: its start lanes (2 m from a 3.5 m lane's centreline, the paper's r)
  max_heading_difference: 0.8
  behind: 5.0
  length: 160.0
  spacing: 1.0
  max_paths: 10        # map paths (lane, lane change) + the map-free path
  reach_accel: 2.0
  reach_margin: 10.0   # m, at least the pure-pursuit lookahead
  decoder_max_accel: 8.0  # m/s^2, model.max_accel: paths ending within that reach are counted
  min_reach: 30.0
  lane_changes: true   # lane-change paths into same-direction neighbour lanes
  lane_change_duration: 4.0      # s of travel of a lane-change path's lateral transition
  lane_change_length: [20.0, 60.0]  # m, bounds of that transition
  exit_lane_changes: false  # also into the exit lane's neighbours, from where a path leaves a junction
  map_free_max_curvature: 0.1    # 1/m, cap of the map-free arc (yaw rate / speed)
  map_free_max_turn: 1.5708      # rad, the arc turns at most this much, then runs straight
  # Entry paths (actors without a start lane: driveways, parking areas, across rings): into the
  # lanes the line ahead reaches within entry_reach, their direction within entry_max_heading
  entry_reach: 30.0    # m, 0 disables entry paths
  entry_max_heading: 1.9  # rad, a little over a right angle (a driveway exit turns either way)
