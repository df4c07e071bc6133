"""Transports: one interface, chosen by URL like pyserial's serial_for_url.

    http://HOST[:PORT][/arduino/]   REST through the Yún's Linux side (rest.RestTransport)
    serial:///dev/ttyACM0           the firmware's USB line console (console.ConsoleTransport);
                                    ?baudrate=250000 for a USB-serial adapter on Serial1 (CONSOLE,1)
    /dev/ttyACM0, COM3              the same, as a bare device name
    loop://, socket://HOST:PORT, rfc2217://… any other pyserial URL, as a line console
    twin                            the digital twin's REST URL from $ISAS_TWIN_URL
"""
from __future__ import annotations

import os
from urllib.parse import parse_qs
from abc import ABC, abstractmethod

from .errors import LinkError

TWIN_ENV = "ISAS_TWIN_URL"
PYSERIAL_SCHEMES = ("loop://", "socket://", "rfc2217://", "spy://", "alt://", "hwgrep://", "cp2110://")


class Transport(ABC):
    """Sends one protocol command and returns its decoded reply (raising the mapped CrawlerError)."""
    url = ""

    @abstractmethod
    def exchange(self, cmd, timeout: float) -> dict:
        """Send cmd, wait at most timeout seconds for its reply, return it decoded."""

    def close(self):
        pass


def resolve_url(url: str) -> str:
    """The URL after expanding 'twin' from the environment."""
    if url == "twin":
        twin = os.environ.get(TWIN_ENV)
        if not twin:
            raise LinkError(f"target 'twin' needs ${TWIN_ENV} (the URL `crawler twin` prints)", not_executed=True)
        return twin
    return url


def open_transport(url: str, password=None, timeout: float = 5.0, **kw) -> Transport:
    url = resolve_url(str(url))
    if url.startswith(("http://", "https://")):
        from .rest import RestTransport
        return RestTransport(url, password=password, timeout=timeout, **kw)
    if url.startswith("serial://"):
        port, _, query = url[len("serial://"):].partition("?")
        for key, values in parse_qs(query, keep_blank_values=True).items():
            if key not in ("baudrate", "baud") or not values[-1].isdigit():
                raise LinkError(f"{url}: only ?baudrate=N is understood", not_executed=True)
            kw["baudrate"] = int(values[-1])
    elif url.startswith(PYSERIAL_SCHEMES) or url.startswith("/") or url.upper().startswith("COM"):
        port = url
    else:
        raise LinkError(f"unknown target {url!r}: use http://HOST[:PORT], serial:///dev/ttyACM0, a pyserial URL "
                        f"or 'twin'", not_executed=True)
    if password is not None:
        raise LinkError("a password applies only to the REST transport", not_executed=True)
    from .console import ConsoleTransport
    return ConsoleTransport(port, timeout=timeout, **kw)
