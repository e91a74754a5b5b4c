"""Which browser origins may drive the API: cross-site websocket hijacking and CSRF.

A browser sends ``Origin`` with every websocket handshake and every cross-site write, and a
page cannot forge it. A request without one is not from a browser page (curl, a tracker,
the tests) and is let through; the token, when set, still applies. An origin is allowed
when its host is loopback, the address the server is bound to, one the operator listed,
or the IP address the request itself was sent to. A host *name* is never trusted merely
because the request's ``Host`` carries it: a page on ``evil.example`` whose DNS answer was
rebound to 127.0.0.1 sends ``Origin`` and ``Host`` both ``evil.example``.
"""

from __future__ import annotations

import ipaddress
from urllib.parse import urlsplit

LOOPBACK_NAMES = frozenset({"localhost"})


def _ip(host: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return None


def is_loopback(host: str) -> bool:
    """``localhost``, ``*.localhost`` or a loopback address (127.0.0.0/8, ::1)."""
    host = host.lower().rstrip(".")
    if host in LOOPBACK_NAMES or host.endswith(".localhost"):
        return True
    ip = _ip(host)
    return ip is not None and ip.is_loopback


def host_of(value: str | None) -> str | None:
    """The lower-case host of an origin (``http://h:1``) or of a ``Host`` header (``h:1``); None if unparsable."""
    if not value:
        return None
    try:
        host = urlsplit(value if "//" in value else f"//{value}").hostname
    except ValueError:
        return None
    return host.lower().rstrip(".") if host else None


class OriginPolicy:
    """Decides whether a request's ``Origin`` may act on the API.

    Args:
        bind_host: the address the server listens on (``127.0.0.1``, ``0.0.0.0``, a name).
        allowed: further hosts whose pages may connect (``--allow-origin``).
    """

    def __init__(self, bind_host: str = "127.0.0.1", allowed: tuple[str, ...] | list[str] = ()):
        unspecified = (ip := _ip(bind_host)) is not None and ip.is_unspecified
        self.hosts = {h for h in (host_of(x) for x in [*([] if unspecified else [bind_host]), *allowed]) if h}

    def allows(self, origin: str | None, host_header: str | None = None) -> bool:
        """True for no ``Origin``, or one whose host is loopback, listed, or the IP the request went to."""
        if origin is None:
            return True
        host = host_of(origin)
        if host is None:  # "null" (a sandboxed frame, a file: page) or garbage
            return False
        if is_loopback(host) or host in self.hosts:
            return True
        return _ip(host) is not None and host == host_of(host_header)
