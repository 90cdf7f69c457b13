"""The ground station's exception tree.

Every error a user can cause (a bad file, a missing camera, a wrong port, a board of
another protocol version) is an ``AgcError``; the CLI prints its message as one line
and exits non-zero, never with a traceback.  Programming errors are not AgcErrors and
keep their tracebacks.
"""


class AgcError(Exception):
    """Base of every user-facing error; ``str(err)`` says what is wrong and what to do."""


class ConfigError(AgcError):
    """A configuration, scenario, camera or colour file is missing or malformed."""


class SourceError(AgcError):
    """A video source (file, camera index, stream URL) cannot be opened or read."""


class LinkError(AgcError):
    """A serial port or MAVLink connection cannot be opened or stopped answering."""


class ProtocolMismatch(LinkError):
    """The peer speaks another major version (or another message set) of the protocol."""


class WaypointFileError(ConfigError):
    """A waypoint file (CSV, QGC WPL, QGroundControl .plan) is unreadable or malformed;
    the message starts with "file:line:"."""
