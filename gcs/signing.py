"""MAVLink 2 message signing on pymavlink's own codec (mavlink.io/en/guide/message_signing).

One key file serves every link: it holds a passphrase, and the key is its SHA-256, as
MAVProxy's ``signing setup PASSPHRASE`` makes it, so MAVProxy with the same passphrase talks to
the same vehicles. Outgoing frames carry this link's link id and a timestamp in 10 µs units since
2015-01-01 that never runs behind the wall clock. An incoming frame is taken only when its
signature is good and its timestamp is newer than the last one of its (link id, system,
component) stream: unsigned, wrongly signed and replayed frames are rejected, each kind counted.

pymavlink (2.4.50) moves a stream's timestamp forward before it checks the signature, so one
forged frame with a far-future timestamp would lock the real sender out; :func:`enable_signing`
installs a check that looks at the signature first (the replay-window fix of pymavlink #1087,
which keeps the stream timestamp moving, is in the pinned version).
"""

from __future__ import annotations

import hashlib
import struct
import time
import types
from pathlib import Path
from typing import Any

from mission.errors import InvalidInput

EPOCH_2015_S = 1420070400
SIGNATURE_LEN = 13  # link id (1), timestamp (6), signature (6)
NEW_STREAM_WINDOW = 6000 * 1000
"""A new stream's first timestamp may lag the newest one seen by one minute (the spec's rule,
in 10 µs units); older is a replay from before this link heard anything of it."""
IFLAG_SIGNED = 0x01
MAX_STREAMS = 256
"""Streams remembered per link: a signed stream needs the key, so only keyed peers add one."""


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte secret key of a passphrase, as MAVProxy's ``signing setup`` derives it."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_signing_key(path: str | Path, *, flag: str = "--signing-key") -> bytes:
    """The key of a key file (its first line is the passphrase); :class:`InvalidInput` naming
    ``flag`` when the file cannot be read or holds no passphrase."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidInput(flag, f"cannot read {path}: {exc.strerror or exc}",
                           "give a file whose first line is the signing passphrase") from None
    except UnicodeDecodeError:
        raise InvalidInput(flag, f"{path} is not UTF-8 text",
                           "give a text file whose first line is the passphrase") from None
    lines = text.splitlines()
    passphrase = lines[0].strip() if lines else ""
    if not passphrase:
        raise InvalidInput(flag, f"{path} holds no passphrase",
                           "write the signing passphrase on the file's first line")
    return key_from_passphrase(passphrase)


def signing_timestamp(now_s: float | None = None) -> int:
    """Now, in the signing timestamp's units: 10 µs since 2015-01-01 00:00 UTC."""
    t = time.time() if now_s is None else now_s
    return max(0, int((t - EPOCH_2015_S) * 100_000))


def is_signed(frame: bytes | bytearray) -> bool:
    """Whether a raw MAVLink 2 frame carries a signature block."""
    return len(frame) > 3 and frame[0] == 0xFD and bool(frame[2] & IFLAG_SIGNED)


def signature_good(frame: bytes | bytearray, key: bytes) -> bool:
    """Whether a signed frame's signature is the key's (whatever its timestamp)."""
    if not is_signed(frame) or len(frame) < SIGNATURE_LEN + 12:
        return False
    h = hashlib.sha256()
    h.update(key)
    h.update(bytes(frame[:-6]))
    return h.digest()[:6] == bytes(frame[-6:])


def rejection(frame: bytes | bytearray, key: bytes) -> str:
    """Why a signing link refused a frame: ``unsigned``, ``bad_signature`` or ``replayed``."""
    if not is_signed(frame):
        return "unsigned"
    return "replayed" if signature_good(frame, key) else "bad_signature"


def _check_signature(self: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    # pymavlink's check with the signature looked at first: a forged frame moves no stream
    key = self.signing.secret_key
    if not signature_good(msgbuf, key):
        return False
    link_id = msgbuf[-13]
    low, high = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
    timestamp = low + (high << 32)
    streams = self.signing.stream_timestamps
    stream = (link_id, src_system, src_component)
    last = streams.get(stream)
    if last is not None:
        if timestamp <= last:
            return False
    elif timestamp + NEW_STREAM_WINDOW < self.signing.timestamp:
        return False
    elif len(streams) >= MAX_STREAMS:
        del streams[next(iter(streams))]
    streams[stream] = timestamp
    self.signing.timestamp = max(self.signing.timestamp, timestamp)
    return True


def enable_signing(codec: Any, key: bytes, *, link_id: int,
                   accept_unsigned: frozenset[int] = frozenset()) -> None:
    """Sign what ``codec`` (a pymavlink ``MAVLink``) sends and check what it parses.

    ``accept_unsigned``: message ids taken unsigned (ArduPilot takes RADIO_STATUS so); anything
    else unsigned becomes a BAD_DATA "Invalid signature" that :func:`rejection` explains.
    """
    if len(key) != 32:
        raise ValueError("a MAVLink signing key is 32 bytes")
    signing = codec.signing
    signing.secret_key = key
    signing.sign_outgoing = True
    signing.link_id = link_id & 0xFF
    signing.timestamp = max(signing.timestamp, signing_timestamp())
    signing.allow_unsigned_callback = (lambda _mav, msg_id: msg_id in accept_unsigned) \
        if accept_unsigned else None
    codec.check_signature = types.MethodType(_check_signature, codec)


def disable_signing(codec: Any) -> None:
    signing = codec.signing
    signing.secret_key = None
    signing.sign_outgoing = False
    signing.allow_unsigned_callback = None
    signing.stream_timestamps.clear()


def keep_timestamp_current(codec: Any) -> None:
    """Before a send: the outgoing timestamp never lags the wall clock (pymavlink adds one per
    frame only; a receiver may judge a stream's first frame against its own clock)."""
    signing = codec.signing
    if signing.sign_outgoing:
        signing.timestamp = max(signing.timestamp, signing_timestamp())


def add_signing_flag(parser: Any, *, keyed: str = "") -> None:
    parser.add_argument("--signing-key", dest="signing_key", metavar="FILE",
                        help="MAVLink 2 signing: a file whose first line is the passphrase "
                             "(the key is its SHA-256, as MAVProxy's 'signing setup' makes it); "
                             "unsigned, wrongly signed and replayed frames are then refused"
                             + (f"; {keyed}" if keyed else ""))


def signing_key_from_args(args: Any) -> bytes | None:
    path = getattr(args, "signing_key", None)
    return None if path is None else load_signing_key(path)
