"""MAVLink link URLs and system ids: the endpoint grammar of ``--mavlink``, ``--mavlink-stride`` and
``--mavlink-sysid`` (the rules are in :mod:`fwformation.io.mavlink`'s docstring, *Links* and *Identity*).

Pure parsing: nothing here opens a socket (:func:`fwformation.io.mavlink.open_link` does). Every
refusal is a :class:`~fwformation.errors.MavlinkError` naming the flag and what is wrong.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from fwformation.errors import MavlinkError

__all__ = ["LinkUrl", "parse_url", "link_urls", "parse_sysids", "DEFAULT_BASE", "SCHEMES"]

#: per profile: the default scheme, host, first port and port stride of vehicle i (the SITLs' conventions)
DEFAULT_BASE = {"px4": ("udpin", "127.0.0.1", 14540, 1), "ardupilot": ("udpin", "127.0.0.1", 14550, 10)}
#: the schemes a link URL may have (``udp`` means ``udpin``)
SCHEMES = ("udpin", "udpout", "udp", "tcp")


@dataclass(frozen=True)
class LinkUrl:
    """A parsed link URL (:func:`parse_url`); ``str()`` gives ``SCHEME:HOST:PORT`` back.

    Attributes
    ----------
    scheme : {"udpin", "udpout", "tcp"}
    host : str
        An address or a host name (resolved when the link opens).
    port : int
        1..65535.
    """
    scheme: str  # udpin | udpout | tcp
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"

    def with_port(self, port: int) -> "LinkUrl":
        """The same link on another port."""
        return LinkUrl(self.scheme, self.host, port)


def parse_url(text: str) -> LinkUrl:
    """``udpin:HOST:PORT`` and friends; MavlinkError naming what is wrong."""
    parts = str(text).split(":")
    if len(parts) != 3:
        raise MavlinkError(f"{text!r}: not a link URL; expected udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
    scheme, host, port_s = parts
    if scheme in ("udpbcast", "mcast"):
        raise MavlinkError(f"{text!r}: broadcast and multicast links are refused (use udpin/udpout to one address)")
    if scheme not in SCHEMES:
        raise MavlinkError(f"{text!r}: unknown scheme {scheme!r} (use udpin, udpout or tcp)")
    if scheme == "udp":
        scheme = "udpin"
    try:
        port = int(port_s)
    except ValueError:
        raise MavlinkError(f"{text!r}: port {port_s!r} is not a number") from None
    if not 1 <= port <= 65535:
        raise MavlinkError(f"{text!r}: port {port} is outside 1..65535")
    if not host:
        raise MavlinkError(f"{text!r}: no host")
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        addr = None  # a host name: resolved when the link opens
    if addr is not None and (addr == ipaddress.ip_address("255.255.255.255") or addr.is_multicast):
        raise MavlinkError(f"{text!r}: {host} is a broadcast/multicast address; nothing is broadcast")
    if addr is not None and scheme in ("udpout", "tcp") and addr.is_unspecified:
        raise MavlinkError(f"{text!r}: cannot send to {host}; give the peer's address")
    return LinkUrl(scheme, host, port)


def link_urls(urls, n: int, profile: str, stride: int | None = None) -> list:
    """The n vehicles' links: explicit URLs (one each), one URL plus a stride, or the profile's defaults."""
    urls = list(urls or [])
    parsed = [parse_url(u) for u in urls]  # a malformed URL is the first thing to say
    if stride is not None and stride < 1:
        raise MavlinkError(f"--mavlink-stride: must be >= 1, got {stride}")
    if not urls:
        scheme, host, base, k = DEFAULT_BASE[profile]
        k = stride or k
        out = [LinkUrl(scheme, host, base + k * i) for i in range(n)]
    elif len(urls) == 1 and (stride is not None or n == 1):
        u = parsed[0]
        out = [u.with_port(u.port + (stride or 0) * i) for i in range(n)]
    else:
        if stride is not None:
            raise MavlinkError(f"--mavlink-stride: applies to a single --mavlink URL, got {len(urls)} URLs")
        if len(urls) != n:
            raise MavlinkError(f"--mavlink: {len(urls)} URL(s) for {n} vehicles; give one per agent (in agent order), "
                               "or one URL and --mavlink-stride K")
        out = parsed
    if out and out[-1].port > 65535:
        raise MavlinkError(f"--mavlink-stride: vehicle {n - 1} would get port {out[-1].port} > 65535")
    seen = {}
    for i, u in enumerate(out):
        key = (u.scheme == "udpin", u.host, u.port)
        if key in seen:
            raise MavlinkError(f"--mavlink: vehicles {seen[key]} and {i} share the link {u}")
        seen[key] = i
    return out


def parse_sysids(text, n: int):
    """``--mavlink-sysid``: ``"2,3,4"`` (one per vehicle) or ``"2"`` (2, 3, 4, ...); None if not given."""
    if text is None:
        return None
    try:
        ids = [int(s) for s in str(text).split(",")]
    except ValueError:
        raise MavlinkError(f"--mavlink-sysid: {text!r} is not a number or a comma-separated list of numbers") from None
    if len(ids) == 1:
        ids = [ids[0] + i for i in range(n)]
    if len(ids) != n:
        raise MavlinkError(f"--mavlink-sysid: {len(ids)} ids for {n} vehicles")
    for s in ids:
        if not 1 <= s <= 255:
            raise MavlinkError(f"--mavlink-sysid: system id {s} is outside 1..255")
    if len(set(ids)) != len(ids):
        raise MavlinkError(f"--mavlink-sysid: system ids repeat: {ids}")
    return ids
