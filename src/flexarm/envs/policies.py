"""Baseline policies for ``FlexibleArmEnv``: a joint PD controller on the target's inverse kinematics."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PDPolicy", "two_link_ik"]


def two_link_ik(x: float, y: float, l1: float, l2: float, near: np.ndarray) -> np.ndarray:
    """Joint angles (θ1, θ2) of a rigid two-link arm reaching (x, y); of the two solutions, the one nearer ``near``."""
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    c2 = min(1.0, max(-1.0, c2))
    best = None
    for s2 in (math.sqrt(1 - c2 * c2), -math.sqrt(1 - c2 * c2)):
        t2 = math.atan2(s2, c2)
        t1 = math.atan2(y, x) - math.atan2(l2 * s2, l1 + l2 * c2)
        th = np.array([t1, t2])
        th = near + (th - near + np.pi) % (2 * np.pi) - np.pi  # the same angles, unwrapped near the current ones
        if best is None or np.linalg.norm(th - near) < np.linalg.norm(best - near):
            best = th
    return best


class PDPolicy:
    """a = clip((kp (θ* − θ) − kd θ̇) / max_torque) with θ* the rigid-arm inverse kinematics of the target."""

    def __init__(self, env, kp=(15.0, 8.0), kd=(3.0, 1.5)) -> None:
        e = env.unwrapped
        if e.n != 2:
            raise ValueError("PDPolicy: the inverse kinematics is that of a two-link arm")
        self.env = e
        self.kp, self.kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
        self.lengths = [link.length for link in e.scenario.arm.links]
        names = e.observation_names
        self.task = e.observe == "task"  # cos θ and sin θ, scaled rates and target
        if self.task:
            self.i_cos = [names.index(f"cos_theta_{i + 1}") for i in range(2)]
            self.i_sin = [names.index(f"sin_theta_{i + 1}") for i in range(2)]
        else:
            self.i_theta = [names.index(f"theta_{i + 1}") for i in range(2)]
        self.i_omega = [names.index(f"omega_{i + 1}") for i in range(2)]
        self.i_target = [names.index("target_x"), names.index("target_y")]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.task:  # back to rad/s and m, θ from its cosine and sine
            obs = obs / self.env._scale
            theta = np.arctan2(obs[self.i_sin].astype(float), obs[self.i_cos].astype(float))
        else:
            theta = obs[self.i_theta].astype(float)
        omega = obs[self.i_omega].astype(float)
        goal = two_link_ik(float(obs[self.i_target[0]]), float(obs[self.i_target[1]]), *self.lengths, theta)
        tau = self.kp * (goal - theta) - self.kd * omega
        return np.clip(tau / self.env.max_torque, -1.0, 1.0).astype(np.float32)
