# micro_iges with the paper's link-length errors as printed (IV-A: [2, 2, 3, 3, 4, 3, 2.3]
# mm, all positive: every approximate link longer than the true one, the approximate tool
# 69.3 mm long against the true 50 mm). Not the default: with it the default circles
# collection and the square's workspace check fail (see README, Robot model).
defaults:
  - micro_iges
  - _self_

link_length_errors: [0.002, 0.002, 0.003, 0.003, 0.004, 0.003, 0.0023]
