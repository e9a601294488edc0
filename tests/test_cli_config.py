"""The config tree: group yamls equal their schema defaults, the real-robot variant."""

from __future__ import annotations

import dataclasses
import os

import pytest
from omegaconf import OmegaConf

from himpc_cli.backends.config import DartBackendConfig, NoiseConfig
from himpc_cli.config.collection import CollectionConfig
from himpc_cli.config.schema import CONF_DIR, CollectStageConfig
from himpc_cli.hydra_bridge import compose_config, split_hydra
from himpc_cli.robot.config import RobotConfig


def composed(*overrides: str) -> CollectStageConfig:
    job, _ = split_hydra(compose_config("collect", list(overrides)))
    return OmegaConf.to_object(job)


def test_default_groups_equal_schema_defaults():
    cfg = composed()
    assert isinstance(cfg, CollectStageConfig)
    assert cfg.robot == RobotConfig()
    assert cfg.backend == DartBackendConfig()
    assert cfg.noise == NoiseConfig()
    assert cfg.collection == CollectionConfig()
    expected = os.environ.get("HIMPC_ROOT") or os.path.join(os.getcwd(), "data")
    assert cfg.paths.root == os.path.abspath(expected)
    assert cfg.seed == 0


def test_smoke_collection():
    assert composed("collection=smoke").collection == dataclasses.replace(
        CollectionConfig(), n_samples=300, sample_period=0.2
    )


def test_real_robot_changes_only_its_fields():
    real = composed("robot=micro_iges_real").robot
    expected = dataclasses.replace(
        RobotConfig(),
        name="micro_iges_real",
        active_motors=[1, 2, 3, 4],
        motor_torque_bounds=[4.3e-3] * 5,
        link_lengths=[0.009, 0.008, 0.010, 0.008, 0.010, 0.006, 0.005],
        link_length_errors=[1e-3, -1e-3, 1.5e-3, -1.5e-3, 2e-3, -1.5e-3, 1.15e-3],
        link_masses=[2e-3, 4e-4, 5e-4, 4e-4, 5e-4, 3e-4, 3e-4],
        link_radius=1.5e-3,
        joint_damping=[0.01, 0.05, 0.05, 0.05, 0.05, 0.15, 0.08],
    )
    assert real == expected


def test_paths_root_override(tmp_path):
    assert composed(f"paths.root={tmp_path}").paths.root == str(tmp_path)


@pytest.mark.parametrize("group", ["robot", "backend", "collection", "noise", "paths"])
def test_every_group_file_starts_from_a_schema(group):
    for path in (CONF_DIR / group).glob("*.yaml"):
        defaults = OmegaConf.load(path).get("defaults")
        assert defaults and defaults[-1] == "_self_", path


def test_link_errors_default_alternates_the_papers_and_all_positive_is_an_option():
    assert RobotConfig().link_length_errors == [2e-3, -2e-3, 3e-3, -3e-3, 4e-3, -3e-3, 2.3e-3]
    assert composed().robot == RobotConfig()
    positive = composed("robot=micro_iges_positive").robot
    assert positive == dataclasses.replace(
        RobotConfig(), link_length_errors=[2e-3, 2e-3, 3e-3, 3e-3, 4e-3, 3e-3, 2.3e-3]
    )
