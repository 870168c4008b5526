"""SecOC-style authentication of the control-path frames (AUTOSAR SecOC in spirit), with
`cryptography`'s AES-128-CMAC; pure: no bus I/O, time or logging.

Secured PDU = authentic PDU | truncated freshness value (FV) | truncated MAC.

The authenticator is the AES-128-CMAC (NIST SP 800-38B, RFC 4493) of

    data ID (2 bytes, big-endian) | authentic PDU | full FV (8 bytes, big-endian)

cut to its most significant `mac_bits` (AUTOSAR SWS SecOC: DataToAuthenticator, MAC
truncation). The FV is a 64-bit counter per data ID, incremented for every frame the
sender protects; only its low `fv_bits` go into the frame. The receiver keeps the latest
accepted FV per data ID and rebuilds the full value as AUTOSAR's counter-based freshness
management does: the upper bits of the latest accepted FV with the received low bits,
and the upper part incremented by one if the received low bits are not greater than the
latest's low bits. A frame is accepted only if that FV lies in (latest, latest + window]
(a replayed or reordered frame, or a jump of more than `window`, fails FRESHNESS) and the
MAC matches (else AUTH); the latest FV advances only on an accepted frame. The freshness
check comes first and costs no CMAC, so a flood of stale frames costs almost nothing.
With few FV bits a frame more than a wrap old can rebuild into the window; the MAC over
the rebuilt FV then rejects it (AUTH).

Profiles (`Profile`): FD_PROFILE (64-bit MAC, 32-bit truncated FV, window 2000 frames),
used by the CAN FD frames of the control path; CLASSIC_PROFILE (AUTOSAR's CAN profile:
24-bit MAC and 8-bit FV, 4 bytes, for an 8-byte classic frame). Their reasons are
beside them.

Keys: 16 random bytes per run (`new_key`), handed to a child process through an
inherited pipe (`send_key` / `key_from_fd`) or a 0600 file (`write_key_file` /
`read_key_file`); never on a command line, in the environment or in the repository.
"""
from __future__ import annotations

import hmac
import os
import stat
from dataclasses import dataclass

from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

KEY_BYTES = 16  # AES-128
FV_BYTES = 8  # the full freshness value: a 64-bit counter, big-endian in the MAC input
FV_MAX = (1 << (8 * FV_BYTES)) - 1
DATA_ID_MAX = 0xFFFF  # two bytes, as the E2EDataID attribute of dbc/abs.dbc

#: Status of `Verifier.verify`: accepted, or the reason the frame was dropped (counted).
OK, AUTH, FRESHNESS = "OK", "auth", "freshness"
REASONS = (AUTH, FRESHNESS)


class KeyFileError(ValueError):
    """A key file or key pipe that must not be used; the message is one line."""


@dataclass(frozen=True)
class Profile:
    """How many MAC and FV bits a secured PDU carries, and the acceptance window (frames)."""

    mac_bits: int
    fv_bits: int
    window: int

    def __post_init__(self) -> None:
        if not (self.mac_bits % 8 == 0 and 8 <= self.mac_bits <= 128):
            raise ValueError(f"mac_bits must be a multiple of 8 in 8..128, got {self.mac_bits}")
        if not 1 <= self.fv_bits <= 8 * FV_BYTES:
            raise ValueError(f"fv_bits must be 1..{8 * FV_BYTES}, got {self.fv_bits}")
        # A replay of the latest frame rebuilds to latest + 2**fv_bits: it must fall outside.
        if not 1 <= self.window < (1 << self.fv_bits):
            raise ValueError(f"window must be 1..2**fv_bits - 1, got {self.window}")

    @property
    def mac_bytes(self) -> int:
        """Bytes of the truncated MAC in the frame."""
        return self.mac_bits // 8

    @property
    def fv_bytes(self) -> int:
        """Bytes of the truncated FV in the frame (big-endian, unused high bits zero)."""
        return (self.fv_bits + 7) // 8

    @property
    def overhead(self) -> int:
        """Bytes SecOC appends to the authentic PDU."""
        return self.fv_bytes + self.mac_bytes


#: CAN FD control frames: 8-byte authentic PDU + 4 (FV) + 8 (MAC) = 20 bytes (DLC 11).
#: 64-bit MAC: NIST SP 800-38B (appendix A) finds 64 bits enough for most uses without a
#: limit on verification failures; a forger flooding a 500k/2M bus (~5300 frames/s) needs
#: about 2**63 / 5300 s (5e7 years) per expected success. 32 FV bits: wrap after 2**32
#: frames (248 days at 200 Hz), so the rebuild never has to guess. Window 2000 frames:
#: 10 s at the 5 ms period, longer than the 5 s reply timeout, so a pause the run
#: survives never leaves a stream outside it.
FD_PROFILE = Profile(mac_bits=64, fv_bits=32, window=2000)
#: AUTOSAR's CAN profile (24-bit CMAC, 8-bit FV): 4 bytes, leaving 4 of a classic frame's 8
#: for E2E and payload; window below 2**8 (a replay of the latest must rebuild outside it).
CLASSIC_PROFILE = Profile(mac_bits=24, fv_bits=8, window=127)
MAC_BITS = FD_PROFILE.mac_bits


def _check_key(key) -> bytes:
    if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_BYTES:
        raise ValueError(f"a SecOC key is {KEY_BYTES} bytes")
    return bytes(key)


class MacKey:
    """One AES-128-CMAC context per key, set up once and copied for every MAC."""

    def __init__(self, key: bytes) -> None:
        self._base = cmac.CMAC(algorithms.AES(_check_key(key)))
        self._ids: dict[int, bytes] = {}

    def tag(self, message: bytes) -> bytes:
        """The full 16-byte AES-CMAC of `message`."""
        ctx = self._base.copy()
        ctx.update(message)
        return ctx.finalize()

    def mac(self, data_id: int, payload: bytes, freshness: int) -> bytes:
        """Full CMAC over data ID (2 bytes BE) | payload | freshness (8 bytes BE)."""
        head = self._ids.get(data_id)
        if head is None:
            if not 0 <= data_id <= DATA_ID_MAX:
                raise ValueError(f"data ID must be 0..{DATA_ID_MAX}, got {data_id}")
            head = self._ids[data_id] = data_id.to_bytes(2, "big")
        if not 0 <= freshness <= FV_MAX:
            raise ValueError(f"freshness value must be 0..{FV_MAX}")
        ctx = self._base.copy()
        ctx.update(head + bytes(payload) + freshness.to_bytes(FV_BYTES, "big"))
        return ctx.finalize()


def authenticator(key: bytes, data_id: int, payload: bytes, freshness: int,
                  mac_bits: int = MAC_BITS) -> bytes:
    """AES-128-CMAC over data ID | payload | full FV, truncated to its first mac_bits
    (a multiple of 8; 128 gives the whole tag). Sets up a context per call: nodes use
    MacKey / Protector / Verifier instead."""
    if not (mac_bits % 8 == 0 and 8 <= mac_bits <= 128):
        raise ValueError(f"mac_bits must be a multiple of 8 in 8..128, got {mac_bits}")
    return MacKey(key).mac(data_id, payload, freshness)[:mac_bits // 8]


class FreshnessSender:
    """Sender-side freshness: a monotonic 64-bit counter per data ID (first value start + 1)."""

    def __init__(self, start: int = 0) -> None:
        self.start = start
        self.last: dict[int, int] = {}

    def next(self, data_id: int) -> int:
        """The FV of the next frame of data_id (the counter is advanced)."""
        value = self.last.get(data_id, self.start) + 1
        if value > FV_MAX:
            raise OverflowError("freshness counter exhausted: a new key is needed")
        self.last[data_id] = value
        return value


class FreshnessReceiver:
    """Receiver-side freshness: the latest accepted FV per data ID, the rebuild of a full FV
    from its truncated bits, and the acceptance window."""

    def __init__(self, fv_bits: int, window: int, start: int = 0) -> None:
        self.fv_bits = fv_bits
        self.mask = (1 << fv_bits) - 1
        self.window = window
        self.start = start
        self.latest: dict[int, int] = {}

    def rebuild(self, data_id: int, truncated: int) -> int:
        """The full FV of a received truncated one: the latest's upper bits with the received
        low bits, the upper part plus one if they are not above the latest's low bits."""
        latest = self.latest.get(data_id, self.start)
        upper = latest & ~self.mask
        if truncated <= latest & self.mask:
            upper += self.mask + 1
        return upper | truncated

    def fresh(self, data_id: int, freshness: int) -> bool:
        """True if freshness is in (latest, latest + window] and fits the 64-bit counter."""
        latest = self.latest.get(data_id, self.start)
        return latest < freshness <= min(latest + self.window, FV_MAX)

    def accept(self, data_id: int, freshness: int) -> None:
        """Advance the latest accepted FV (call only after the MAC verified)."""
        self.latest[data_id] = freshness


class Protector:
    """Sender side: appends the truncated FV and MAC to an authentic PDU."""

    def __init__(self, key: bytes, profile: Profile = FD_PROFILE, start: int = 0) -> None:
        self.key = MacKey(key)
        self.profile = profile
        self.freshness = FreshnessSender(start)
        self._fv_mask = (1 << profile.fv_bits) - 1

    def protect(self, data_id: int, payload: bytes) -> bytes:
        """The secured PDU: payload | low fv_bits of the next FV | first mac_bits of the MAC."""
        p = self.profile
        fv = self.freshness.next(data_id)
        mac = self.key.mac(data_id, payload, fv)
        return bytes(payload) + (fv & self._fv_mask).to_bytes(p.fv_bytes, "big") + mac[:p.mac_bytes]


class Verifier:
    """Receiver side: checks freshness, then the MAC; counts the drops by reason."""

    def __init__(self, key: bytes, profile: Profile = FD_PROFILE, start: int = 0) -> None:
        self.key = MacKey(key)
        self.profile = profile
        self.freshness = FreshnessReceiver(profile.fv_bits, profile.window, start)
        self.counts = dict.fromkeys(REASONS, 0)
        self.accepted = 0

    def verify(self, data_id: int, secured: bytes) -> str:
        """OK (and the FV advances), or FRESHNESS / AUTH (counted, state unchanged)."""
        verdict, fv = self._check(data_id, secured)
        if verdict != OK:
            self.counts[verdict] += 1
            return verdict
        self.freshness.accept(data_id, fv)
        self.accepted += 1
        return OK

    def check(self, data_id: int, secured: bytes) -> str:
        """What verify would answer now, with nothing counted and the FV not advanced (a node
        asks this of a frame it acts on before its turn to be received: the lockstep's end)."""
        return self._check(data_id, secured)[0]

    def _check(self, data_id: int, secured: bytes) -> tuple[str, int]:
        """(verdict, rebuilt FV): freshness first (no CMAC for a stale frame), then the MAC."""
        p = self.profile
        n = len(secured) - p.overhead
        truncated = int.from_bytes(secured[n:n + p.fv_bytes], "big") if n >= 0 else -1
        if n < 0 or truncated > self.freshness.mask:  # no valid sender makes these
            return AUTH, -1
        fv = self.freshness.rebuild(data_id, truncated)
        if not self.freshness.fresh(data_id, fv):
            return FRESHNESS, fv
        mac = self.key.mac(data_id, secured[:n], fv)
        if not hmac.compare_digest(mac[:p.mac_bytes], secured[n + p.fv_bytes:]):
            return AUTH, fv
        return OK, fv


def payload_of(secured: bytes, profile: Profile = FD_PROFILE) -> bytes:
    """The authentic PDU of a secured one (act on it only after `verify` returned OK)."""
    return bytes(secured[:len(secured) - profile.overhead])


# --- keys -------------------------------------------------------------------------------

def new_key() -> bytes:
    """A fresh random AES-128 key (os.urandom)."""
    return os.urandom(KEY_BYTES)


def write_key_file(path, key: bytes) -> None:
    """Create `path` with mode 0600 (never over an existing file: O_EXCL) holding the key."""
    key = _check_key(key)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot create the key file ({exc.strerror})") from None
    try:
        os.fchmod(fd, 0o600)  # whatever the umask left
        _write_all(fd, key)
    finally:
        os.close(fd)


def _check_private(what: str, st: os.stat_result) -> None:
    """A key's file (or named pipe) must be this user's and closed to group and others."""
    if st.st_mode & 0o077:
        raise KeyFileError(f"{what}: group or others may read or write it "
                           f"(mode {stat.S_IMODE(st.st_mode):04o}); chmod 600 it")
    if st.st_uid != os.geteuid():
        raise KeyFileError(f"{what}: owned by another user (uid {st.st_uid})")


def read_key_file(path) -> bytes:
    """The key in `path`; refused if it is not a regular file of 16 bytes owned by this user
    and unreadable and unwritable by group and others."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # a FIFO must not block
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot open the key file ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"{path}: not a regular file")
        _check_private(str(path), st)
        if st.st_size != KEY_BYTES:
            raise KeyFileError(f"{path}: a key file holds exactly {KEY_BYTES} bytes, "
                               f"this one {st.st_size}")
        key = _read_exactly(fd, KEY_BYTES + 1)
    finally:
        os.close(fd)
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"{path}: a key file holds exactly {KEY_BYTES} bytes")
    return key


def send_key(fd: int, key: bytes) -> None:
    """Write the key into a pipe a child inherited (the parent's side of key_from_fd)."""
    _write_all(fd, _check_key(key))


def key_from_fd(fd: int) -> bytes:
    """The key from an inherited file descriptor, with the checks of read_key_file: a pipe
    (the launcher's) or a regular file, this user's and closed to group and others, holding
    exactly 16 bytes up to its end (the writer closes it after the key: a longer key is
    refused, not cut to 16 bytes)."""
    what = f"key fd {fd}"
    try:
        st = os.fstat(fd)
    except OSError as exc:
        raise KeyFileError(f"{what}: {exc.strerror}") from None
    if not (stat.S_ISFIFO(st.st_mode) or stat.S_ISREG(st.st_mode)):
        raise KeyFileError(f"{what}: not a pipe or a regular file")
    _check_private(what, st)
    key = b""
    while len(key) <= KEY_BYTES:
        try:
            chunk = os.read(fd, KEY_BYTES + 1 - len(key))
        except OSError as exc:
            raise KeyFileError(f"{what}: {exc.strerror}") from None
        if not chunk:
            break
        key += chunk
    if len(key) < KEY_BYTES:
        raise KeyFileError(f"{what}: closed after {len(key)} of {KEY_BYTES} key bytes")
    if len(key) > KEY_BYTES:
        raise KeyFileError(f"{what}: more than {KEY_BYTES} bytes before its end (a key is "
                           f"exactly {KEY_BYTES})")
    return key


def _read_exactly(fd: int, limit: int) -> bytes:
    data = b""
    while len(data) < limit:
        chunk = os.read(fd, limit - len(data))
        if not chunk:
            break
        data += chunk
    return data


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
