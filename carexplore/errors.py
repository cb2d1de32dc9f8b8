"""Errors the command line turns into one readable line and exit code 2."""


class UserError(ValueError):
    """Bad input from the user: an unknown name, a malformed file, a value out of range.

    The message is one line that names the problem and the fix; `run.py` prints it without a
    traceback and exits with status 2.
    """


class ScenarioError(UserError):
    """A scenario file (TOML or ROS map) that cannot be loaded: the message names file and key."""
