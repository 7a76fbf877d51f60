"""The project's exception tree. Every user-facing error names the bad value and the fix."""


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
