"""Batched quaternion helpers (xyzw, as robosuite's observations) for the scripted experts."""

from __future__ import annotations

import math

import torch

__all__ = ["quat_mul", "quat_conj", "quat_to_axis_angle", "quat_yaw", "yaw_quat", "rotate", "wrap_angle"]


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a ⊗ b`` of xyzw quaternions (broadcasting over leading dims)."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        -1,
    )


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([-q[..., :3], q[..., 3:]], -1)


def quat_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """Rotation vector (axis × angle, angle in [0, π]) of unit xyzw quaternions."""
    q = torch.where(q[..., 3:4] < 0, -q, q)
    v, w = q[..., :3], q[..., 3]
    norm = v.norm(dim=-1)
    angle = 2.0 * torch.atan2(norm, w)
    scale = torch.where(norm > 1e-8, angle / norm.clamp_min(1e-8), torch.full_like(norm, 2.0))
    return v * scale.unsqueeze(-1)


def yaw_quat(yaw: torch.Tensor) -> torch.Tensor:
    """xyzw quaternion of a rotation by ``yaw`` about world z."""
    half = 0.5 * yaw
    zeros = torch.zeros_like(yaw)
    return torch.stack([zeros, zeros, torch.sin(half), torch.cos(half)], -1)


def rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors ``v`` by unit quaternions ``q``."""
    vq = torch.cat([v, torch.zeros_like(v[..., :1])], -1)
    return quat_mul(quat_mul(q, vq), quat_conj(q))[..., :3]


def quat_yaw(q: torch.Tensor) -> torch.Tensor:
    """Heading of the body x-axis in the world xy-plane (for objects resting upright)."""
    x_axis = rotate(q, torch.tensor([1.0, 0.0, 0.0], dtype=q.dtype).expand_as(q[..., :3]))
    return torch.atan2(x_axis[..., 1], x_axis[..., 0])


def wrap_angle(a: torch.Tensor, period: float = 2 * math.pi) -> torch.Tensor:
    """Wrap angles into ``[-period/2, period/2)``."""
    return torch.remainder(a + period / 2, period) - period / 2
