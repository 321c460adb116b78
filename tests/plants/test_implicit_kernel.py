"""The compiled ``K``, ``D`` of the implicit step against the numpy reference path."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from wbqp.errors import InvalidInput
from wbqp.plants.implicit import ElasticFriction, StiffForceJacobians

pytest.importorskip("numba")


@dataclass(frozen=True)
class Pads:
    stiffness: float = 5e4
    damping: float = 20.0
    friction: tuple[float, ...] = (0.8, 0.9, 1.0, 0.7)
    friction_velocity: float = 1e-3


def _inputs(rng: np.random.Generator, nv: int, tips: int = 4):
    normals = rng.normal(size=(tips, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    forces = rng.uniform(-1.0, 5.0, tips)  # some pads off
    velocities = rng.normal(scale=2e-3, size=(tips, 3))
    velocities[0] = 0.3e-12 * normals[0]  # one at rest (the s ~ 0 branch)
    return (
        rng.normal(size=(tips, 6, nv)),
        normals,
        forces,
        velocities,
        rng.normal(scale=0.03, size=(tips, 3)),
        rng.uniform(0.0, 0.004, tips),
    )


def _elastic(rng: np.random.Generator, tips: int = 4) -> ElasticFriction:
    stick = np.array([True, False, False, True])[:tips]
    slip = np.array([False, True, False, False])[:tips]
    direction = rng.normal(size=(tips, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return ElasticFriction(
        2e4, 5.0, stick, slip, np.where(slip, 0.4, 0.0), np.where(slip[:, None], direction, 0.0)
    )


@pytest.mark.parametrize("object_dofs", [0, 3, 6])
@pytest.mark.parametrize("friction", ["viscous", "elastic"])
@pytest.mark.parametrize("derivatives", [False, True])
def test_the_kernel_is_the_numpy_path(object_dofs, friction, derivatives):
    rng = np.random.default_rng(object_dofs + 10 * derivatives + (friction == "elastic"))
    nv = 9
    damping = rng.uniform(0.0, 0.1, nv)
    reference = StiffForceJacobians(nv, object_dofs, damping, compiled=False)
    compiled = StiffForceJacobians(nv, object_dofs, damping, compiled=True)
    args = _inputs(rng, nv)
    extra: dict[str, object] = {}
    if derivatives:
        extra = {
            "dtau_dq": rng.normal(size=(nv, nv)),
            "dtau_dv": rng.normal(size=(nv, nv)),
            "dtau_dforce": rng.normal(size=(nv, 4)),
        }
    if friction == "elastic":
        extra["elastic"] = _elastic(rng)
    K0, D0 = reference(args[0], Pads(), *args[1:], **extra)
    K1, D1 = compiled(args[0], Pads(), *args[1:], **extra)
    assert K1.shape == K0.shape == (nv + object_dofs,) * 2
    for ours, want in ((K1, K0), (D1, D0)):
        scale = max(float(np.abs(want).max()), 1.0)
        np.testing.assert_allclose(ours, want, rtol=0, atol=1e-12 * scale)
    assert np.abs(D0 - np.diag(np.diag(D0))).max() > 0.0  # the pads and friction couple


def test_a_pad_without_force_and_without_slip_adds_only_the_joint_damping():
    rng = np.random.default_rng(3)
    nv = 5
    args = list(_inputs(rng, nv))
    args[2] = np.full(4, -1.0)  # every pad off
    for compiled in (False, True):
        K, D = StiffForceJacobians(nv, 3, np.full(nv, 0.2), compiled=compiled)(
            args[0], Pads(), *args[1:]
        )
        assert not K.any()
        np.testing.assert_array_equal(D, np.diag(np.r_[np.full(nv, -0.2), np.zeros(3)]))


def test_bad_object_dofs_are_refused():
    with pytest.raises(InvalidInput, match="object_dofs"):
        StiffForceJacobians(3, 2, compiled=True)
