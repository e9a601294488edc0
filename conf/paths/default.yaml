# Artifact store location (PathsConfig, himpc_cli/config/schema.py).
defaults:
  - paths_schema
  - _self_

root: ${himpc_default_root:}   # $HIMPC_ROOT, else ./data in the working directory
