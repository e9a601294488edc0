"""scripts/real_jacobian_check.py: the model-against-robot tip Jacobian comparison."""

from __future__ import annotations

import numpy as np
from script_module import load_script

check = load_script("real_jacobian_check")


def test_compare_finds_the_scale_and_the_self_motion_leak() -> None:
    true_j = np.array([[2.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.5, 0.0]])
    # the model: 3x the robot's sensitivity on the first two motors, and its self-motion
    # (the 4th motor) is the robot's first motor direction instead of the robot's 4th
    model_j = np.array([[0.0, 0.0, 0.0, 6.0], [0.0, 3.0, 0.0, 0.0], [0.0, 0.0, 0.5, 0.0]])
    thetas = np.random.default_rng(0).normal(size=(4, 4))
    result = check.compare(lambda t: model_j @ t * 1e-3, lambda t: true_j @ t * 1e-3, thetas, 1e-3)
    np.testing.assert_allclose(result["model_singular_values_mm_per_rad"], [6.0, 3.0, 0.5])
    np.testing.assert_allclose(result["true_singular_values_mm_per_rad"], [2.0, 1.0, 0.5])
    # the model's null direction is motor 1, along which the true tip moves 2 mm/rad in x
    np.testing.assert_allclose(
        result["true_tip_along_model_self_motion_mm_per_rad"], [2.0, 0.0, 0.0], atol=1e-9
    )


def test_bad_arguments_exit_2(capsys) -> None:
    assert check.main(["run-x", "--root", "/nonexistent", "--every", "0"]) == 2
    assert "error:" in capsys.readouterr().err
