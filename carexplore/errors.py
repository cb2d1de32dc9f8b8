"""Errors the command line turns into one readable line and an exit code.

`UserError` (bad input) exits 2; `Interrupted` (SIGINT, SIGTERM, SIGHUP) exits 128 + the signal
number, the shell's convention (130, 143, 129).
"""

from __future__ import annotations

import signal


class UserError(ValueError):
    """Bad input from the user: an unknown name, a malformed file, a value out of range.

    The message is one line that names the problem and the fix; `run.py` prints it without a
    traceback and exits with status 2.
    """


class ScenarioError(UserError):
    """A scenario file (TOML or ROS map) that cannot be loaded: the message names file and key."""


class ConfigError(UserError):
    """A configuration value out of its range, raised by the config dataclasses themselves.

    `key` is "section.field" (or "field" for the scenario's own fields), `problem` says what is
    wrong; the scenario loader prefixes the file: "FILE: section.field: problem".
    """

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"{key}: {problem}")
        self.key = key
        self.problem = problem


class Interrupted(BaseException):
    """A run or a task set stopped by a signal (a BaseException, like KeyboardInterrupt, so that
    no `except Exception` swallows it).

    `signal_name` is "SIGINT", "SIGTERM" or "SIGHUP"; `exit_code` is 128 + its number. Whoever
    catches it may fill `run_dir` (the folder that holds what was written, None if none) and
    `detail` (a few words for the user's one line).
    """

    def __init__(self, signal_name: str, detail: str = "") -> None:
        super().__init__(f"interrupted by {signal_name}" + (f"; {detail}" if detail else ""))
        self.signal_name = signal_name
        self.detail = detail
        self.run_dir: str | None = None

    @property
    def exit_code(self) -> int:
        """128 + the signal's number: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP."""
        return 128 + int(getattr(signal, self.signal_name, signal.SIGTERM))
