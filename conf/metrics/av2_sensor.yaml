# data=av2_sensor (Argoverse 2 sensor logs, 10 Hz, 6 s): scored by the Argoverse 2 rules.
defaults:
  - av2
  - _self_
