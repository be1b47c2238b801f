# @package _global_
# The paper's GoalNet-1T: 1 trajectory mode(s) per goal path, regressed in the path frame.
defaults:
  - override /model: goalnet

model:
  temporal_modes: 1
