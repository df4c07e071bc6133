"""One exception hierarchy for everything that can go wrong talking to a crawler (requests-style).

    CrawlerError
    ├── LinkError         the link is down or was lost (ConnectionError)
    ├── AuthError         the Yún's REST API refused the credentials (PermissionError)
    ├── CrawlerTimeout    no reply in time (TimeoutError)
    ├── ProtocolError     a reply that is not the protocol's JSON
    └── FirmwareError     the firmware answered {"err":N,"name":...}
        ├── CommandRejected   syntax, range or state errors; ArgumentError when the SDK refuses before sending
        │   └── Busy          a gait is running
        └── HardwareFault     sonar, IMU or EEPROM faults; NoEcho when a sonar heard nothing at all

`not_executed` is True only when it is known that the command did not run (the firmware rejected it, or it
never left the host); moving commands are retried only then.
"""
from __future__ import annotations

from ._errors import ERRORS

ERROR_BY_NAME = {name: code for code, (name, *_rest) in ERRORS.items()}


class CrawlerError(Exception):
    not_executed = False

    def __init__(self, message="", *, not_executed=None, command=None):
        super().__init__(message)
        if not_executed is not None:
            self.not_executed = not_executed
        self.command = command


class LinkError(CrawlerError, ConnectionError):
    """The link to the crawler is down or was lost."""


class AuthError(CrawlerError, PermissionError):
    """401 (no credentials) or 403 (wrong credentials) from the Yún's REST API."""
    not_executed = True


class CrawlerTimeout(CrawlerError, TimeoutError):
    """No complete reply within the timeout."""


class ProtocolError(CrawlerError):
    """A reply that does not decode as the protocol's JSON for the command sent."""


class FirmwareError(CrawlerError):
    """The firmware answered with an error code from docs/errors.csv."""
    not_executed = True

    def __init__(self, code, name=None, message=None, **kw):
        table = ERRORS.get(code)
        self.code = code
        self.name = name or (table[0] if table else f"error_{code}")
        self.http_status = table[1] if table else None
        self.kind = table[2] if table else "unknown"
        self.description = table[3] if table else ""
        super().__init__(message or f"{self.name} (error {code}): {self.description}".rstrip(": "), **kw)


class CommandRejected(FirmwareError):
    """The command was not executed: unknown, malformed, out of range, or refused in the current state."""


class ArgumentError(CommandRejected, ValueError):
    """The SDK refused the command before sending it, with the error the firmware would have given."""


class Busy(CommandRejected):
    """A gait is running; only STOP, STATUS and IMU are taken."""


class HardwareFault(FirmwareError):
    """A sensor or actuator fault reported by the firmware (or found by the SDK)."""


class NoEcho(HardwareFault):
    """A sonar request in which no reading had an echo (nothing within range, or nothing wired)."""

    def __init__(self, sensor, message=None, **kw):
        self.sensor = sensor
        super().__init__(None, "no_echo", message or f"sonar {sensor}: no reading had an echo", **kw)


class ImuAbsent(HardwareFault):
    """The IMU did not answer on the I2C bus."""


def firmware_error(code, name=None, command=None) -> FirmwareError:
    """The exception for a firmware error reply, chosen by the error's kind in the table."""
    table = ERRORS.get(code)
    table_name = table[0] if table else name
    if table_name == "busy":
        cls = Busy
    elif table_name == "imu_absent":
        cls = ImuAbsent
    elif table and table[2] == "hardware":
        cls = HardwareFault
    else:
        cls = CommandRejected
    return cls(code, table_name or name, command=command)


def argument_error(name, detail, command=None) -> ArgumentError:
    code = ERROR_BY_NAME[name]
    return ArgumentError(code, name, f"{name}: {detail}", command=command)
