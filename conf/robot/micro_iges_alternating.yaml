# micro_iges with alternating signs on the paper's link-length error magnitudes,
# [+2, −2, +3, −3, +4, −3, +2.3] mm (the approximate tool 53.3 mm long against the true
# 50 mm; the project's default before the paper's all-positive set).
defaults:
  - micro_iges
  - _self_

link_length_errors: [0.002, -0.002, 0.003, -0.003, 0.004, -0.003, 0.0023]
