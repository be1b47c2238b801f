# The LightningModule that trains and evaluates every net (ptnet.lit_module); a model config
# adds its net, loss, optimizer and scheduler.
_target_: ptnet.lit_module.TrajectoryModule
dt: ${data.dt}
future_steps: ${data.future_steps}
metrics: ${metrics}
# The evaluated population (data.samples.population): test/<key> scores its primary actors;
# for AV2's focal population test/scored/<key> scores the focal + scored tracks too.
population: ${data.samples.population}
# m/s, the edges of the current-speed bands of test/by_speed/<band>/<key> (src/ptnet/metrics/
# speed_bands.py): each band's actor count, ade, fde, the suite's keys at its largest k and the
# goal metrics.
speed_bands: [0.5, 3.0, 6.0, 20.0]
# Who predicts the evaluated actors the model cannot serve, per reason (src/ptnet/models/
# fallback.py): model, constant_velocity (the current speed along the current heading) or
# stationary. Counted per reason in summary.txt and test_metrics.json (population/fallback/*).
fallback:
  other_type: constant_velocity     # a type outside data.samples.actor_types (a pedestrian)
  short_history: constant_velocity  # not observed at every history step
  teleport: constant_velocity       # a tracking jump in the history
  stationary: stationary            # standing now (and over the history) with no lane path; a standing actor with one is the model's
  no_lane: model                    # no lane within reach: the net's map-free path serves it
