"""himpc's Hydra config tree, installed as the package ``himpc_conf`` (package data: the
yaml files). Found by ``himpc_cli/config/sources.py``; nothing to import here."""
