"""The artifact store: immutable, atomically written, content-addressed artifacts
(datasets now; models and runs later) under ``paths.root``. See ``artifacts.py``."""

from himpc_cli.store.artifacts import ArtifactStore, canonical_json, content_id

__all__ = ["ArtifactStore", "canonical_json", "content_id"]
