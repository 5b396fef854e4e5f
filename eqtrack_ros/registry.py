"""What the package has, by name only: the robots, the analytic controllers of each, the rotor frames.

Nothing here imports jax or the robot models (importing them costs about 1 s of CPU, more on a loaded machine),
so a node can refuse a bad `system`, `controller` or `frame` parameter, print its `--help`, and the recorder can
choose its topics, in a fraction of a second (docs/startup.md).

The implementations register against these names: `systems.SYSTEMS` and the controller table in
`controllers.py` call `check_implemented` when they are imported, which raises if a name is missing on either
side or a robot's `wrench_input` disagrees with `ACTUATOR_COMMANDS` here. Adding a robot or a controller is
therefore one line here and one there (docs/extending.md), and the two cannot drift apart.
"""

from __future__ import annotations

# robot -> whether its command is actuator values (cmd_rotor_thrusts) rather than a body wrench
# (the negation of its System class's `wrench_input`); in registration order (the first is listed first)
ACTUATOR_COMMANDS: dict[str, bool] = {
    "particle": False,
    "astrobee": False,
    "quadrotor": True,
}

# robot -> its analytic controllers; the first is the robot's analytic controller (Table I, the default of
# `eqtrack robustness`), the others re-tuned versions of it (for model-mismatch plants)
CONTROLLERS: dict[str, tuple[str, ...]] = {
    "particle": ("pd",),
    "astrobee": ("geometric",),
    "quadrotor": ("geometric", "geometric_realistic"),
}

# the tracker's and the sim's `frame` parameter ("" = the profile's own rotor layout; systems/mounting.py)
FRAMES: tuple[str, ...] = ("", "plus", "x")


def system_names() -> list[str]:
    return list(ACTUATOR_COMMANDS)


def takes_actuator_commands(name: str) -> bool:
    """Whether a known robot's commands are actuator values (cmd_rotor_thrusts), not a body wrench."""
    return ACTUATOR_COMMANDS.get(name, False)


def controller_names(system: str) -> list[str]:
    """The analytic controllers registered for `system` (none for an unknown name)."""
    return list(CONTROLLERS.get(system, ()))


def controllers_text() -> str:
    """Each robot's analytic controllers in one line ("particle: pd; astrobee: geometric; ..."), for help texts."""
    return "; ".join(f"{s}: {', '.join(controller_names(s))}" for s in system_names() if controller_names(s))


def check_implemented(what: str, implemented: dict, declared: dict) -> None:
    """RuntimeError unless `implemented` (built from the implementations) equals `declared` (from this module),
    names and order alike: called at import by systems/__init__.py and controllers.py."""
    if list(implemented.items()) != list(declared.items()):
        raise RuntimeError(f"the {what} implemented ({implemented}) differ from those named in "
                           f"eqtrack_ros/registry.py ({declared}): register a new one in both places")
