# data=synthetic, the embedded town (10 Hz, 6 s, like Argoverse 2): scored by the Argoverse 2
# rules, which the docs recommend for it (docs/metrics.md) (brier-minFDE also scores the mode probabilities).
defaults:
  - av2
  - _self_
