# data=synthetic_quick: the town's suite.
defaults:
  - synthetic
  - _self_
