# Primary config of `himpc emulate` (schema: EmulateStageConfig in
# himpc_cli/config/schema.py): the emulated drives and tracker on backend.bus.
defaults:
  - emulate_schema
  - robot: micro_iges
  - backend: hardware
  - noise: default
  - paths: default
  - _himpc_hydra
  - _self_

seed: 0            # emulated measurement noise [-]
duration: null     # wall-clock seconds to run; null: until Ctrl-C
