# @package _global_
# The paper's GoalNet-3T: 3 trajectory mode(s) per goal path, regressed in the path frame.
defaults:
  - override /model: goalnet

model:
  temporal_modes: 3
