"""MAVLink 2 message signing: the shared secret, our links' signing, SETUP_SIGNING.

The key file (``--mavlink-signing-key FILE``, ``fwformation vehicle
--signing-key FILE``) holds the 32-byte secret, either as 32 raw bytes or as
64 hexadecimal digits (surrounding white space ignored); anything else is an
input error naming the file. Make one with ``head -c 32 /dev/urandom > key``.

Signing follows the MAVLink 2 specification (pymavlink's implementation): a
13-byte signature block (link id, 48-bit timestamp in 10 us units since
2015-01-01 00:00 UTC, the first 6 bytes of SHA-256 over key + message).
A receiver accepts a signed message only if the signature matches and its
timestamp is newer than the last one of that (link, system, component)
stream, and, for a new stream, at most one minute older than its own clock.

What each vehicle does with it (see ``docs/sitl.md``):

* ``fwformation vehicle --signing-key FILE`` accepts only messages signed
  with that key and signs what it sends;
* ArduPilot stores the key sent in SETUP_SIGNING (refused while armed),
  signs from then on and drops unsigned or wrongly signed messages on every
  link except serial0 (channel 0, which it trusts as a USB port): so the
  SITL fleet talks to ArduPlane on its serial1;
* the PX4 build in ``../shared/sitl`` (between v1.15 and v1.16) has no
  signing support: it ignores SETUP_SIGNING and accepts everything.
"""

from __future__ import annotations

import os
import stat
import string
import time

from fwformation.errors import MavlinkError

__all__ = ["KEY_BYTES", "load_key", "signing_timestamp", "sign_link", "send_setup_signing"]

KEY_BYTES = 32
EPOCH_2015_S = 1420070400  # 2015-01-01 00:00:00 UTC, the MAVLink signing epoch


def load_key(path) -> bytes:
    """The 32-byte secret of a key file: 32 raw bytes, or 64 hex digits.

    Parameters
    ----------
    path : str or path-like
        The key file.

    Returns
    -------
    bytes
        The secret, 32 bytes.

    Raises
    ------
    MavlinkError
        One line naming the file and what is wrong with it (missing,
        unreadable, wrong length, not hexadecimal, all zero).
    """
    p = os.fspath(path)
    try:  # without blocking: a FIFO or a device is refused, not waited on
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise MavlinkError(f"{p}: the signing key must be a regular file")
            data = os.read(fd, 4096)
        finally:
            os.close(fd)
    except FileNotFoundError:
        raise MavlinkError(f"{p}: signing key file not found") from None
    except OSError as exc:
        raise MavlinkError(f"{p}: cannot read the signing key: {exc.strerror or exc}") from None
    key = None
    if len(data) == KEY_BYTES:
        key = bytes(data)
    else:
        text = data.strip()
        if len(text) == 2 * KEY_BYTES and all(chr(c) in string.hexdigits for c in text):
            key = bytes.fromhex(text.decode("ascii"))
        elif text and all(chr(c) in string.hexdigits for c in text):
            raise MavlinkError(f"{p}: a hexadecimal signing key needs {2 * KEY_BYTES} digits, got {len(text)}")
    if key is None:
        raise MavlinkError(f"{p}: not a signing key: expected {KEY_BYTES} bytes (or {2 * KEY_BYTES} hex digits), "
                           f"got {len(data)} bytes; make one with: head -c 32 /dev/urandom > {p}")
    if not any(key):
        raise MavlinkError(f"{p}: the signing key is all zero (MAVLink reads an all-zero key as 'signing off')")
    return key


def signing_timestamp(now_s: float | None = None) -> int:
    """The MAVLink signing clock now: 10 us units since 2015-01-01 UTC (wall clock)."""
    now = time.time() if now_s is None else float(now_s)
    return int(max(now - EPOCH_2015_S, 0.0) * 100_000)


def sign_link(conn, key: bytes, link_id: int, accept_unsigned: bool = True, timestamp: int | None = None) -> None:
    """Sign everything ``conn`` (a pymavlink connection) sends from now on.

    ``accept_unsigned``: whether unsigned or wrongly signed messages *from the
    peer* are still delivered (our side of a link to a vehicle that is not set
    up yet); ``fwformation vehicle`` passes False. ``timestamp``: the first
    signing timestamp (default: now).
    """
    cb = (lambda _mav, _msgid: True) if accept_unsigned else (lambda _mav, _msgid: False)
    conn.setup_signing(bytes(key), sign_outgoing=True, allow_unsigned_callback=cb,
                       initial_timestamp=signing_timestamp() if timestamp is None else int(timestamp), link_id=int(link_id) & 0xFF)


def send_setup_signing(conn, target_system: int, target_component: int, key: bytes) -> int:
    """Send SETUP_SIGNING with the key and the present signing time; returns that timestamp.

    Sent before our own link signs (a vehicle without a key accepts it
    either way); the caller then signs with a timestamp no older than the
    one returned, which the vehicle's replay check requires.
    """
    ts = signing_timestamp()
    conn.mav.setup_signing_send(int(target_system), int(target_component), bytes(key), ts)
    return ts
