# @package _global_
# The leader cap (model.leader_cap, beyond the paper) on the town with the in-lane halts at the
# rate calibrated on the real sensor logs (halt_probability 0.35; docs/town.md, Town calibration):
# PTNet-1T with the interaction features, without and with the cap, 3 seeds, full training data.
defaults:
  - base/multirun

sweep_name: interaction_halts
sweep_quick_seeds: 0   # the seeds of `sweep.py interaction_halts --quick`
data:
  source:
    config:
      halt_probability: 0.35
hydra:
  sweeper:
    params:
      model: ptnet
      data.train_fraction: 1.0
      seed: 0,1,2
      data.samples.interaction: true
      model.leader_cap.enabled: false,true
