# micro_iges with the paper's link-length errors [2, 2, 3, 3, 4, 3, 2.3] mm all positive
# (IV-A gives magnitudes without signs): every approximate link longer, the approximate
# tool 69.3 mm against the true 50 mm. The true tips of the paper's training circles then
# lie ~10 mm from the tracked circle (the default alternates the signs).
defaults:
  - micro_iges
  - _self_

link_length_errors: [0.002, 0.002, 0.003, 0.003, 0.004, 0.003, 0.0023]
