# Actor selection, goal paths and labels, shared by every dataset (metres, radians).
_target_: ptnet.data.samples.SampleConfig
actor_types: [vehicle]
min_motion: 2.0        # m over the window; below it the actor is parked
max_step_speed: 70.0   # m/s between two steps of the window; faster is a teleport jump, dropped
match_distance: 1.5    # m, largest cross-track of a future that matches a path
match_heading: 0.6     # rad
goal_feature_stride: 5
scene_lane_radius: 60.0
drop_infeasible_ground_truth: false  # true: drop windows whose ground truth breaks the limits
paths:
  _target_: ptnet.data.paths.PathConfig
  search_radius: 2.0   # m, the paper's r
  max_heading_difference: 0.8
  behind: 5.0
  length: 160.0
  spacing: 1.0
  max_paths: 8
  reach_accel: 2.0
  reach_margin: 10.0   # m, at least the pure-pursuit lookahead
  min_reach: 30.0
