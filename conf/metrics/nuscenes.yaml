# Top-k metrics by the nuScenes prediction challenge's rules (nuscenes-devkit's MinADEK, MinFDEK,
# MissRateTopK, OffRoadRate): minADE and minFDE each minimised on its own over the k most probable
# modes; a miss is a top k whose every mode strays >= 2 m at some step; the off-road rate needs a
# drivable-area map (data=nuscenes). Chosen by data=nuscenes; `metrics=<suite>` overrides it.
_target_: ptnet.metrics.leaderboards.NuScenesSuite
top_k: [1, 5, 10]
miss_threshold: 2.0    # m
modes: 10              # K: the ranked modes every model gives every actor (>= the largest top_k)
mode_separation: 1.0   # m: modes whose final positions are closer are merged into the more probable
monitor: min_ade_k1    # the key (val/<key>) checkpoints are selected on, lower is better:
# the most probable mode's ADE, so the classification counts (min_ade_k5 ignores it)
# test/off_road_rate; false for data without a drivable-area map. Like the devkit's OffRoadRate,
# over every mode the submission holds: each actor's K most probable modes, K the largest top_k
# (the predict.submission=nuscenes file holds exactly K = 10 modes per instance)
off_road: true
