# @package _global_
# The paper's PTNet-3T: 3 temporal mode(s) per goal path.
defaults:
  - override /model: ptnet

model:
  temporal_modes: 3
