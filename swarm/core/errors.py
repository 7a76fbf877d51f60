"""The project's exception tree. Every user-facing error names the bad value and the fix."""

from enum import IntEnum


class SwarmError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(SwarmError):
    """A flag, parameter or option has a value that cannot be used."""


class ScenarioError(ConfigError):
    """A scenario file cannot be read or does not describe a valid world."""


class BusError(SwarmError):
    """The Zenoh session cannot be opened or used (port in use, bad endpoint)."""


class DecodeError(SwarmError):
    """A message on the bus is malformed. `reason` is a short code used for counting."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class ExitCode(IntEnum):
    """What `swarm up` (and the other commands) exit with; summary.json repeats it."""

    SUCCESS = 0  # the run ended and met its success criterion
    USER_ERROR = 1  # a bad flag, scenario, folder or endpoint: nothing ran
    NO_SUCCESS = 2  # the run ended without success: lost, collided, not arrived, timed out, failed
    INTERRUPTED = 130  # stopped by Ctrl-C (SIGINT) or SIGTERM


class RecordError(SwarmError):
    """The run record cannot be written (a full disk, a folder that became unwritable)."""

    def __init__(self, path: object, exc: OSError):
        super().__init__(f"cannot write the run record {str(path)!r} ({exc.strerror or exc}); "
                         "free space there or choose another --run-dir")


class RunError(SwarmError):
    """A run under test (swarm.testing) ended, or failed to start, when it was expected to go on."""


class WaitTimeout(RunError):
    """A wait of swarm.testing ran out before what it waited for happened."""
