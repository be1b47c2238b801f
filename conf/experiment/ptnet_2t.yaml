# @package _global_
# The paper's PTNet-2T: 2 temporal mode(s) per goal path.
defaults:
  - override /model: ptnet

model:
  temporal_modes: 2
