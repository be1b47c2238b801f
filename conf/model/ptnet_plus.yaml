# PTNet+ (one step beyond the paper): curvature also limited by speed,
# |kappa| <= min(M_c, a_c / v^2), so centripetal acceleration stays below the 10 m/s^2 limit.
defaults:
  - ptnet

name: ptnet_plus
decoder:
  max_centripetal_accel: 9.0   # m/s^2, a_c
