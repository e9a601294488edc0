"""himpc: BNN-based hierarchical MPC pipeline for a tendon-driven surgical robot."""
