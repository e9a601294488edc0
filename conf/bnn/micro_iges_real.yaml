# BNN models of the real Micro-IGES (paper IV-B-1): 4 motors (roll fixed), kinematic 1x20,
# dynamic 8 inputs with 30 and 10 hidden units. Inputs come from the data's columns.
defaults:
  - micro_iges
  - _self_

dynamic:
  hidden: [30, 10]
train:
  max_epochs: 1500               # 2700 samples: more epochs for the same number of steps
  patience: 150
