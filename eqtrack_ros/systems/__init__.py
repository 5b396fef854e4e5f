"""The robots: one module each, same small interface (see base.System)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from .. import config, registry
from .astrobee import Astrobee, AstrobeeProfile
from .base import PROFILE_DIR, System, check_profile_shapes, load_profile
from .particle import Particle, ParticleProfile, PointMassState
from .quadrotor import Quadrotor, QuadrotorProfile
from .rigid_body import RigidBodyState
from ..robust import check_section

SYSTEMS: dict[str, tuple[type[System], type]] = {
    "particle": (Particle, ParticleProfile),
    "astrobee": (Astrobee, AstrobeeProfile),
    "quadrotor": (Quadrotor, QuadrotorProfile),
}


# the names, and which robots take actuator commands, are also in registry.py (jax-free, for start-up checks)
registry.check_implemented("systems", {name: not cls.wrench_input for name, (cls, _) in SYSTEMS.items()},
                           registry.ACTUATOR_COMMANDS)
system_names = registry.system_names
takes_actuator_commands = registry.takes_actuator_commands


def make_system(name: str, profile_path: str | Path | None = None) -> System:
    """Build a system from its shipped profile (or a user profile YAML of the same schema)."""
    if name not in SYSTEMS:
        raise config.ConfigError(f"unknown system '{name}'; known systems: {system_names()}")
    if profile_path is None:
        return _default_system(name)
    cls, profile_cls = SYSTEMS[name]
    profile, path = load_profile(profile_cls, name, profile_path)
    _check(cls, profile, path)
    return cls(profile)


@lru_cache(maxsize=None)
def _default_system(name: str) -> System:
    cls, profile_cls = SYSTEMS[name]
    profile, path = load_profile(profile_cls, name)
    _check(cls, profile, path)
    return cls(profile)


def _check(cls, profile, path) -> None:
    check_profile_shapes(profile, cls.action_dim, str(path))
    if getattr(profile, "robust", None) is not None:

        check_section(profile.robust, cls, f"{path}: robust")


__all__ = [
    "PROFILE_DIR",
    "SYSTEMS",
    "Astrobee",
    "Particle",
    "PointMassState",
    "Quadrotor",
    "RigidBodyState",
    "System",
    "make_system",
    "system_names",
    "takes_actuator_commands",
]
