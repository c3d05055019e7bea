"""Environments: one package per environment, registered by name and as Gymnasium envs.

`import vqbet_cli.envs` registers every environment with Gymnasium, so
`gymnasium.make("vqbet/PushT-v0")` works after it; without the import,
`gymnasium.make("vqbet_cli.envs:vqbet/PushT-v0")` imports it first.
"""

from __future__ import annotations

from vqbet_cli.envs.registry import ENVS, EnvSpec, env_names, get_spec, make_env

__all__ = ["ENVS", "EnvSpec", "env_names", "get_spec", "make_env", "register_gymnasium_envs"]


def register_gymnasium_envs() -> None:
    import gymnasium

    for spec in ENVS.values():
        if spec.gym_id not in gymnasium.registry:
            gymnasium.register(id=spec.gym_id, entry_point=spec.make)


register_gymnasium_envs()
