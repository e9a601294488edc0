"""Hysteresis-aware control (``tracking/direction.py``): a direction-aware kinematic group
fixed at a direction, the online direction rule, and the controller of the held direction."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from himpc_cli.collection.hysteresis import command_directions
from himpc_cli.control.models import analytic_bnn
from himpc_cli.models.artifact import LearnedGroup, LearnedModel
from himpc_cli.models.columns import GroupColumns
from himpc_cli.tracking.direction import (
    DirectionHeldController,
    DirectionModels,
    DirectionTracker,
    fix_inputs,
    has_direction_inputs,
)

N = 2


def direction_bnn() -> object:
    """A closed-form group of x = [θ (2); d (2)] with 3 outputs, plus a variance Hessian
    whose blocks are distinct numbers, so a wrong slice shows."""
    x = ca.SX.sym("x", 2 * N)
    mean = ca.vertcat(ca.sin(x[0]) + 0.1 * x[2], x[1] * x[3], x[0] * x[1] - x[2] * x[3])
    var = ca.vertcat(x[0] ** 2 + x[2] ** 2, 1 + x[1] ** 2 * x[3] ** 2, 2 + x[0] * x[3])
    bnn = analytic_bnn(2 * N, mean, var, x, "kin")
    xm = ca.MX.sym("x", 2 * N)
    blocks = [ca.reshape(ca.DM(np.arange(16.0) + 100 * e), 4, 4) * (1 + xm[0]) for e in range(3)]
    hessian = ca.Function("kin_var_hessian_gn", [xm], [ca.horzcat(*blocks)])
    return dataclasses.replace(bnn, var_hessian_gn=hessian)


def test_fix_inputs_is_the_group_at_the_held_direction():
    bnn = direction_bnn()
    d = np.array([-1.0, 1.0])
    fixed = fix_inputs(bnn, N, d)
    assert fixed.mean.size1_in(0) == N and fixed.mean.is_a("SXFunction")
    for theta in (np.array([0.3, -0.7]), np.array([-1.2, 0.4])):
        x = np.concatenate([theta, d])
        np.testing.assert_allclose(fixed.mean(theta), bnn.mean(x))
        np.testing.assert_allclose(fixed.var(theta), bnn.var(x))
        m, v = fixed.mean_var(theta)
        np.testing.assert_allclose(m, bnn.mean(x))
        full = np.asarray(bnn.var_hessian_gn(x))
        blocks = np.asarray(fixed.var_hessian_gn(theta))
        assert blocks.shape == (N, 3 * N)
        for e in range(3):
            np.testing.assert_allclose(
                blocks[:, e * N : (e + 1) * N], full[:N, e * 2 * N : e * 2 * N + N]
            )
    # the θ-Jacobian of the fixed mean is the full one's θ columns
    th = ca.SX.sym("t", N)
    jac = ca.Function("j", [th], [ca.jacobian(fixed.mean(th), th)])
    xs = ca.SX.sym("x", 2 * N)
    full_jac = ca.Function("J", [xs], [ca.jacobian(bnn.mean(xs), xs)])
    theta = np.array([0.2, 0.5])
    np.testing.assert_allclose(jac(theta), np.asarray(full_jac(np.r_[theta, d]))[:, :N])


def test_direction_rule_without_and_with_travel():
    commands = np.array(
        [
            [0.0, 0.0],
            [0.1, -0.1],
            [0.2, -0.1],
            [0.15, -0.35],
            [0.15, -0.2],
            [-0.2, -0.25],
            [-0.1, 0.3],
        ]
    )
    plain = DirectionTracker(N, travel=0.0)
    online = np.array([plain.update(c) for c in commands])
    np.testing.assert_array_equal(online[1:], command_directions(commands)[1:])
    trigger = DirectionTracker(N, travel=0.3)
    held = np.array([trigger.update(c) for c in commands])
    # motor 0 flips only after going 0.3 back from its maximum 0.2 (at -0.2: 0.4 back);
    # motor 1 goes negative from home (flip at -0.35), then back up 0.65 (flip again)
    np.testing.assert_array_equal(held[:, 0], [1, 1, 1, 1, 1, -1, -1])
    np.testing.assert_array_equal(held[:, 1], [1, 1, 1, -1, -1, -1, 1])
    trigger.reset()
    np.testing.assert_array_equal(trigger.direction, [1.0, 1.0])


class FakeController:
    """Records its steps and resets; returns the models' key as its decision."""

    def __init__(self, models: object) -> None:
        self.key = models.key
        self.dt = 0.2
        self.steps = 0
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def step(self, state: object, progress: object) -> tuple[float, ...]:
        self.steps += 1
        return self.key


def test_the_controller_of_the_held_direction_steps_and_is_reset_when_switched_to():
    built: list[tuple[float, ...]] = []

    def build(key: tuple[float, ...]) -> object:
        built.append(key)
        return SimpleNamespace(key=key, bounds="b", tip_numeric=lambda th: key)

    models = DirectionModels(build, N)
    controller = DirectionHeldController(models, FakeController)
    controller.reset()
    states = [np.array(c) for c in ([0.1, 0.1], [0.2, 0.2], [-0.2, 0.3], [-0.3, 0.4], [0.2, 0.5])]
    keys = [controller.step(SimpleNamespace(theta_cmd=c), None) for c in states]
    assert keys == [(1.0, 1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0), (1.0, 1.0)]
    assert controller.switches == 2 and sorted(set(built)) == [(-1.0, 1.0), (1.0, 1.0)]
    assert models.tip_numeric(None) == (1.0, 1.0) and models.bounds == "b"  # delegation
    flipped = controller._controllers[(-1.0, 1.0)]
    assert flipped.steps == 2 and flipped.resets == 1


def test_direction_inputs_are_recognised():
    def model(inputs: list[str]) -> LearnedModel:
        columns = GroupColumns(inputs=inputs, targets=["p_x"], baseline=["p_app_x"])
        return LearnedModel("md-x", {"kinematic": LearnedGroup(None, columns)})

    assert has_direction_inputs(model(["theta_0", "theta_dir_0"]))
    assert not has_direction_inputs(model(["theta_0", "theta_1"]))


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__])
