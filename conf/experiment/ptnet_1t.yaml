# @package _global_
# The paper's PTNet-1T: 1 temporal mode(s) per goal path.
defaults:
  - override /model: ptnet

model:
  temporal_modes: 1
