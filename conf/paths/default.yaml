# Artifact store location (PathsConfig, himpc_cli/config/schema.py).
defaults:
  - paths_schema
  - _self_

root: ${himpc_repo_root:}/data   # <repo>/data; override with paths.root=/some/dir
