"""Gymnasium environments of flexarm models: ``gymnasium.make("flexarm/FlexibleArm-v0")``, and N arms stepped in
one compiled call: ``gymnasium.make_vec("flexarm/FlexibleArm-v0", num_envs=N)``.

Importing this package registers the environment (Gymnasium's ``gymnasium.envs`` entry point does it
too, so that ``gymnasium.make`` finds it without the import).
"""

from __future__ import annotations

__all__ = ["FlexibleArmEnv", "FlexibleArmVectorEnv", "register_envs", "ENV_ID", "REACH_ID", "REACH_SETTINGS"]

ENV_ID = "flexarm/FlexibleArm-v0"
#: ``reach`` set for a standard learner (docs/envs.md: the settings and their reasons).
REACH_ID = "flexarm/FlexibleArmReach-v0"
REACH_SETTINGS = {"task": "reach", "dt": 0.02, "horizon": 3.0, "reward": "precision", "success_bonus": 1.0,
                  "observe": "task"}


def register_envs() -> None:
    """Register ``flexarm/FlexibleArm-v0`` and ``flexarm/FlexibleArmReach-v0`` with Gymnasium (idempotent)."""
    import gymnasium as gym

    for env_id, kwargs in ((ENV_ID, {}), (REACH_ID, REACH_SETTINGS)):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="flexarm.envs.arm:FlexibleArmEnv",
                         vector_entry_point="flexarm.envs.vector:FlexibleArmVectorEnv", max_episode_steps=None,
                         kwargs=dict(kwargs))


def __getattr__(name: str):
    if name == "FlexibleArmEnv":
        from .arm import FlexibleArmEnv

        return FlexibleArmEnv
    if name == "FlexibleArmVectorEnv":
        from .vector import FlexibleArmVectorEnv

        return FlexibleArmVectorEnv
    raise AttributeError(name)


register_envs()
