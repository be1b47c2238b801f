# Top-k metrics by the Argoverse 2 motion-forecasting leaderboard's rules (ptnet.metrics.leaderboards):
# minFDE over the k most probable modes; minADE is the ADE of that min-FDE mode; a miss is a
# min-FDE above 2 m; brier-minFDE adds (1 - p)^2, p the min-FDE mode's probability normalised over
# the k modes. Chosen by data=av2, av2_sensor and the town; `metrics=<suite>` overrides it.
_target_: ptnet.metrics.leaderboards.Av2Suite
top_k: [1, 6]
miss_threshold: 2.0    # m
modes: 6               # K: the ranked modes every model gives every actor (>= the largest top_k)
mode_separation: 1.0   # m: modes whose final positions are closer are merged into the more probable
monitor: brier_min_fde_k6   # the key (val/<key>) checkpoints are selected on, lower is better;
# it scores the probabilities too (a k = 6 minimum alone ignores which mode is ranked first)
