"""SecOC core (dbc/secoc.py): the CMAC against RFC 4493, freshness rebuild and window,
protect/verify statuses, and the key file / key pipe rules."""
from __future__ import annotations

import os
import socket
import stat
import subprocess
import sys

import pytest
from hypothesis import given, settings, strategies as st

from dbc import secoc

RFC_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC_M = bytes.fromhex(
    "6bc1bee22e409f96e93d7e117393172a" "ae2d8a571e03ac9c9eb76fac45af8e51"
    "30c81c46a35ce411e5fbc1191a0a52ef" "f69f2445df4f9b17ad2b417be66c3710")
#: RFC 4493 section 4: AES-128-CMAC of the first 0, 16, 40 and 64 bytes of RFC_M.
RFC_TAGS = {0: "bb1d6929e95937287fa37d129b756746", 16: "070a16b46b4d4144f79bdd9dd04a287c",
            40: "dfa66747de9ae63030ca32611497c827", 64: "51f0bebf7e3b9d92fc49741779363cfe"}
KEY = secoc.new_key()  # fresh per test session: no key in the repository (RFC_KEY is RFC 4493's)
OTHER_KEY = secoc.new_key()
DATA_ID = 2562  # VALVE_CMD's E2EDataID in dbc/abs.dbc
PAYLOAD = bytes.fromhex("a5030080004000ff")


# --- the CMAC -------------------------------------------------------------------------

def test_rfc4493_empty_message_through_the_precomputed_context():
    assert secoc.MacKey(RFC_KEY).tag(b"").hex() == RFC_TAGS[0]


@pytest.mark.parametrize("length", [16, 40, 64])
def test_rfc4493_vectors_through_authenticator(length):
    """The MAC input is data ID (2 bytes) | payload | FV (8 bytes): split an RFC message so."""
    m = RFC_M[:length]
    data_id = int.from_bytes(m[:2], "big")
    fv = int.from_bytes(m[-8:], "big")
    assert secoc.authenticator(RFC_KEY, data_id, m[2:-8], fv, mac_bits=128).hex() == RFC_TAGS[length]


def test_authenticator_is_the_first_mac_bits_of_the_tag():
    full = secoc.MacKey(KEY).tag(DATA_ID.to_bytes(2, "big") + PAYLOAD + (7).to_bytes(8, "big"))
    assert secoc.authenticator(KEY, DATA_ID, PAYLOAD, 7) == full[:8]  # MAC_BITS 64
    assert secoc.authenticator(KEY, DATA_ID, PAYLOAD, 7, mac_bits=24) == full[:3]


@pytest.mark.parametrize("bit", range(64))
def test_the_mac_covers_every_bit_of_the_full_fv(bit):
    fv = 0x0123456789ABCDEF
    assert (secoc.authenticator(KEY, DATA_ID, PAYLOAD, fv)
            != secoc.authenticator(KEY, DATA_ID, PAYLOAD, fv ^ (1 << bit)))


@pytest.mark.parametrize("bad", [dict(mac_bits=12), dict(mac_bits=0), dict(mac_bits=136),
                                 dict(data_id=0x10000), dict(data_id=-1), dict(freshness=-1),
                                 dict(freshness=1 << 64), dict(key=bytes(15)), dict(key=bytes(32))])
def test_authenticator_refuses_out_of_range_inputs(bad):
    args = dict(key=KEY, data_id=DATA_ID, payload=PAYLOAD, freshness=1) | bad
    with pytest.raises(ValueError):
        secoc.authenticator(**args)


# --- profiles and freshness ------------------------------------------------------------

def test_fd_profile_fills_a_20_byte_frame_after_an_8_byte_authentic_pdu():
    assert 8 + secoc.FD_PROFILE.overhead == 20
    assert (secoc.FD_PROFILE.mac_bits, secoc.FD_PROFILE.fv_bits) == (64, 32)
    assert secoc.CLASSIC_PROFILE.overhead == 4  # 24-bit MAC + 8-bit FV


@pytest.mark.parametrize("args", [(12, 8, 10), (64, 0, 1), (64, 65, 1), (64, 8, 0), (64, 8, 256)])
def test_profile_refuses_impossible_settings(args):
    with pytest.raises(ValueError):
        secoc.Profile(*args)


def test_sender_counts_per_data_id_from_start_plus_one():
    s = secoc.FreshnessSender(start=41)
    assert [s.next(1), s.next(1), s.next(2), s.next(1)] == [42, 43, 42, 44]


def test_sender_refuses_to_wrap_the_64_bit_counter():
    s = secoc.FreshnessSender(start=secoc.FV_MAX - 1)
    assert s.next(1) == secoc.FV_MAX
    with pytest.raises(OverflowError):
        s.next(1)


@pytest.mark.parametrize("latest, received, full", [
    (0x1FF, 0x05, 0x205),   # not above the latest's low bits (0xFF): upper part + 1
    (0x1FF, 0xFF, 0x2FF),   # equal: + 1 as well (a replay rebuilds a whole wrap ahead)
    (0x105, 0x06, 0x106),   # above: same upper part
    (0x105, 0x04, 0x204),   # an older frame: a wrap ahead, outside any window < 256
    (0, 0x01, 0x01),
])
def test_rebuild_of_the_truncated_fv(latest, received, full):
    r = secoc.FreshnessReceiver(fv_bits=8, window=100)
    r.accept(7, latest)
    assert r.rebuild(7, received) == full


def test_window_is_latest_exclusive_to_latest_plus_window_inclusive():
    r = secoc.FreshnessReceiver(fv_bits=32, window=10, start=100)
    assert [r.fresh(1, v) for v in (99, 100, 101, 110, 111)] == [False, False, True, True, False]


# --- protect / verify ---------------------------------------------------------------

def pair(profile=secoc.FD_PROFILE, tx_key=KEY, rx_key=KEY, start=0):
    return secoc.Protector(tx_key, profile, start), secoc.Verifier(rx_key, profile)


def test_round_trip_and_layout():
    tx, rx = pair()
    frames = [tx.protect(DATA_ID, PAYLOAD) for _ in range(50)]
    assert all(len(f) == 20 and f[:8] == PAYLOAD for f in frames)
    assert [int.from_bytes(f[8:12], "big") for f in frames[:3]] == [1, 2, 3]
    assert frames[0][12:] == secoc.authenticator(KEY, DATA_ID, PAYLOAD, 1)
    assert [rx.verify(DATA_ID, f) for f in frames] == [secoc.OK] * 50
    assert secoc.payload_of(frames[0]) == PAYLOAD
    assert rx.accepted == 50 and rx.counts == {secoc.AUTH: 0, secoc.FRESHNESS: 0}


@settings(max_examples=200, deadline=None)
@given(payload=st.binary(min_size=0, max_size=44), data=st.data())
def test_any_single_bit_flip_is_rejected_and_changes_nothing(payload, data):
    tx, rx = pair()
    assert rx.verify(DATA_ID, tx.protect(DATA_ID, payload)) == secoc.OK
    good = tx.protect(DATA_ID, payload)
    bit = data.draw(st.integers(0, 8 * len(good) - 1), label="bit")
    bad = bytearray(good)
    bad[bit // 8] ^= 0x80 >> (bit % 8)
    status = rx.verify(DATA_ID, bytes(bad))
    fv_field = range(8 * len(payload), 8 * (len(payload) + 4))
    if bit in fv_field and not rx.freshness.fresh(DATA_ID, rx.freshness.rebuild(
            DATA_ID, int.from_bytes(bad[len(payload):len(payload) + 4], "big"))):
        assert status == secoc.FRESHNESS  # the flipped FV left the window: no CMAC needed
    else:
        assert status == secoc.AUTH  # payload, MAC, or an FV flip that stays in the window
    assert rx.verify(DATA_ID, good) == secoc.OK  # the rejected frame did not advance the FV


@pytest.mark.parametrize("bit", range(16))
def test_a_flipped_data_id_fails_auth(bit):
    tx, rx = pair()
    assert rx.verify(DATA_ID ^ (1 << bit), tx.protect(DATA_ID, PAYLOAD)) == secoc.AUTH


@pytest.mark.parametrize("mac_bits", [8, 24, 64, 128])
def test_a_flip_in_the_mac_fails_auth_at_every_truncation(mac_bits):
    tx, rx = pair(secoc.Profile(mac_bits, 16, 100))
    f = tx.protect(DATA_ID, PAYLOAD)
    for byte in range(len(f) - mac_bits // 8, len(f)):
        bad = bytearray(f)
        bad[byte] ^= 0x01
        assert rx.verify(DATA_ID, bytes(bad)) == secoc.AUTH
    assert rx.verify(DATA_ID, f) == secoc.OK


@pytest.mark.parametrize("profile", [secoc.FD_PROFILE, secoc.Profile(64, 64, 100),
                                     secoc.Profile(64, 8, 100), secoc.CLASSIC_PROFILE])
def test_replay_of_an_accepted_frame_fails_freshness(profile):
    tx, rx = pair(profile)
    f = tx.protect(DATA_ID, PAYLOAD)
    assert rx.verify(DATA_ID, f) == secoc.OK
    assert [rx.verify(DATA_ID, f) for _ in range(3)] == [secoc.FRESHNESS] * 3
    assert rx.counts[secoc.FRESHNESS] == 3 and rx.accepted == 1


def test_check_is_a_dry_run_of_verify():
    """Verifier.check answers what verify would, and changes nothing: a frame checked twice is
    OK twice, a broken one is AUTH but not counted, and verify then still accepts the frame
    once (its freshness was not spent by the checks)."""
    tx, rx = pair()
    f = tx.protect(DATA_ID, PAYLOAD)
    broken = f[:-1] + bytes([f[-1] ^ 1])
    assert [rx.check(DATA_ID, f) for _ in range(2)] == [secoc.OK] * 2
    assert rx.check(DATA_ID, broken) == secoc.AUTH
    assert rx.counts == {secoc.AUTH: 0, secoc.FRESHNESS: 0} and rx.accepted == 0
    assert rx.verify(DATA_ID, f) == secoc.OK
    assert rx.check(DATA_ID, f) == secoc.FRESHNESS and rx.accepted == 1


def test_freshness_is_checked_before_any_cmac(monkeypatch):
    """A replay flood costs no CMAC: the window check rejects it first."""
    tx, rx = pair()
    f = tx.protect(DATA_ID, PAYLOAD)
    assert rx.verify(DATA_ID, f) == secoc.OK
    calls = []
    real = rx.key.mac
    monkeypatch.setattr(rx.key, "mac", lambda *a: calls.append(a) or real(*a))
    assert [rx.verify(DATA_ID, f) for _ in range(10)] == [secoc.FRESHNESS] * 10
    assert calls == []
    assert rx.verify(DATA_ID, tx.protect(DATA_ID, PAYLOAD)) == secoc.OK and len(calls) == 1


def test_the_window_never_passes_the_end_of_the_64_bit_counter():
    r = secoc.FreshnessReceiver(fv_bits=32, window=2000, start=secoc.FV_MAX - 5)
    assert r.fresh(1, secoc.FV_MAX) and not r.fresh(1, secoc.FV_MAX + 1)
    tx, rx = secoc.Protector(KEY, start=secoc.FV_MAX - 6), secoc.Verifier(KEY, start=secoc.FV_MAX - 6)
    assert rx.verify(DATA_ID, tx.protect(DATA_ID, PAYLOAD)) == secoc.OK  # FV_MAX - 5
    forged = bytearray(tx.protect(DATA_ID, PAYLOAD))
    forged[8:12] = (0).to_bytes(4, "big")  # rebuilds past 2**64 - 1: FRESHNESS, no exception
    assert rx.verify(DATA_ID, bytes(forged)) == secoc.FRESHNESS


def test_replay_of_a_recorded_sequence_gets_nothing_accepted():
    tx, rx = pair()
    recorded = [tx.protect(DATA_ID, PAYLOAD) for _ in range(30)]
    assert [rx.verify(DATA_ID, f) for f in recorded] == [secoc.OK] * 30
    assert {rx.verify(DATA_ID, f) for f in recorded} == {secoc.FRESHNESS}
    assert rx.accepted == 30


def test_reordered_frames_fail_freshness():
    tx, rx = pair()
    f1, f2, f3, f4 = (tx.protect(DATA_ID, PAYLOAD) for _ in range(4))
    assert [rx.verify(DATA_ID, f) for f in (f2, f1, f4, f3)] == [
        secoc.OK, secoc.FRESHNESS, secoc.OK, secoc.FRESHNESS]


def test_lost_frames_within_the_window_are_bridged():
    tx, rx = pair()
    frames = [tx.protect(DATA_ID, PAYLOAD) for _ in range(2001)]
    assert rx.verify(DATA_ID, frames[1999]) == secoc.OK  # FV 2000 = latest 0 + window
    assert rx.verify(DATA_ID, frames[2000]) == secoc.OK


@pytest.mark.parametrize("profile", [secoc.FD_PROFILE, secoc.Profile(64, 8, 100)])
def test_a_jump_beyond_the_window_fails_freshness(profile):
    tx, rx = pair(profile, start=profile.window)  # first FV: window + 1
    f = tx.protect(DATA_ID, PAYLOAD)
    assert rx.verify(DATA_ID, f) == secoc.FRESHNESS
    edge_tx, edge_rx = pair(profile, start=profile.window - 1)  # first FV: window
    assert edge_rx.verify(DATA_ID, edge_tx.protect(DATA_ID, PAYLOAD)) == secoc.OK


def test_truncated_fv_wraps_are_rebuilt_across_1000_frames_with_losses():
    """8 FV bits wrap every 256 frames; bursts of up to 99 lost frames stay in the window."""
    profile = secoc.Profile(mac_bits=64, fv_bits=8, window=100)
    tx, rx = pair(profile)
    frames = [tx.protect(DATA_ID, i.to_bytes(2, "big")) for i in range(1000)]
    delivered = [f for i, f in enumerate(frames) if not (i % 7 == 3 or 400 <= i < 499)]
    assert all(rx.verify(DATA_ID, f) == secoc.OK for f in delivered)
    assert rx.freshness.latest[DATA_ID] == 1000 and rx.accepted == len(delivered)
    assert rx.verify(DATA_ID, frames[994]) == secoc.FRESHNESS  # FV 995 rebuilds to 1251
    # FV 501, two wraps old, aliases to 1013 (in the window): the MAC over 1013 rejects it.
    assert rx.verify(DATA_ID, frames[500]) == secoc.AUTH


def test_classic_profile_round_trip_in_8_bytes():
    tx, rx = pair(secoc.CLASSIC_PROFILE)
    frames = [tx.protect(DATA_ID, PAYLOAD[:4]) for _ in range(600)]
    assert all(len(f) == 8 for f in frames)
    assert all(rx.verify(DATA_ID, f) == secoc.OK for f in frames)


def test_a_wrong_key_gets_nothing_accepted():
    tx, rx = pair(rx_key=OTHER_KEY)
    statuses = [rx.verify(DATA_ID, tx.protect(DATA_ID, PAYLOAD)) for _ in range(500)]
    assert rx.accepted == 0 and set(statuses) == {secoc.AUTH}
    assert rx.counts[secoc.AUTH] == 500


@settings(max_examples=100, deadline=None)
@given(mac=st.binary(min_size=8, max_size=8), payload=st.binary(max_size=8))
def test_a_forged_frame_with_a_fresh_fv_fails_auth(mac, payload):
    tx, rx = pair()
    genuine = tx.protect(DATA_ID, payload)
    forged = genuine[:-8] + mac
    expected = secoc.OK if forged == genuine else secoc.AUTH
    assert rx.verify(DATA_ID, forged) == expected


def test_a_frame_shorter_than_fv_and_mac_fails_auth():
    _, rx = pair()
    assert rx.verify(DATA_ID, bytes(11)) == secoc.AUTH


def test_an_fv_field_above_fv_bits_fails_auth():
    profile = secoc.Profile(mac_bits=64, fv_bits=4, window=8)
    tx, rx = pair(profile)
    f = bytearray(tx.protect(DATA_ID, PAYLOAD))
    f[8] |= 0x10  # a bit the 4-bit FV never sets
    assert rx.verify(DATA_ID, bytes(f)) == secoc.AUTH


@settings(max_examples=50, deadline=None)
@given(payloads=st.lists(st.binary(max_size=8), min_size=1, max_size=40))
def test_round_trip_of_random_payloads_on_two_data_ids(payloads):
    tx, rx = pair()
    for i, p in enumerate(payloads):
        data_id = 2561 + i % 2
        f = tx.protect(data_id, p)
        assert rx.verify(data_id, f) == secoc.OK and secoc.payload_of(f) == p


# --- keys -----------------------------------------------------------------------------

def test_new_key_is_16_random_bytes():
    a, b = secoc.new_key(), secoc.new_key()
    assert len(a) == len(b) == 16 and a != b


def test_key_file_round_trip_is_0600(tmp_path):
    path = tmp_path / "k"
    old = os.umask(0)  # even with a permissive umask the file is 0600
    try:
        secoc.write_key_file(path, KEY)
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert secoc.read_key_file(path) == KEY


def test_write_key_file_never_overwrites(tmp_path):
    path = tmp_path / "k"
    path.write_bytes(b"old")
    with pytest.raises(secoc.KeyFileError, match="cannot create"):
        secoc.write_key_file(path, KEY)
    assert path.read_bytes() == b"old"


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620, 0o602, 0o660])
def test_read_key_file_refuses_group_or_other_access(tmp_path, mode):
    path = tmp_path / "k"
    secoc.write_key_file(path, KEY)
    path.chmod(mode)
    with pytest.raises(secoc.KeyFileError, match="chmod 600") as exc:
        secoc.read_key_file(path)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("content", [b"", bytes(15), bytes(17), bytes(32)])
def test_read_key_file_refuses_a_wrong_length(tmp_path, content):
    path = tmp_path / "k"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    os.write(fd, content)
    os.close(fd)
    with pytest.raises(secoc.KeyFileError, match="exactly 16 bytes"):
        secoc.read_key_file(path)


def test_read_key_file_refuses_what_is_not_a_regular_file(tmp_path):
    (tmp_path / "d").mkdir(mode=0o700)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo, 0o600)
    for path in (tmp_path / "d", fifo):  # the FIFO has no writer: must not block
        with pytest.raises(secoc.KeyFileError, match="not a regular file"):
            secoc.read_key_file(path)


def test_read_key_file_of_a_missing_file_is_one_line(tmp_path):
    with pytest.raises(secoc.KeyFileError, match="cannot open") as exc:
        secoc.read_key_file(tmp_path / "missing")
    assert "\n" not in str(exc.value)


def test_key_from_fd_through_a_pipe_in_two_writes():
    r, w = os.pipe()
    try:
        os.write(w, KEY[:5])
        os.write(w, KEY[5:])
        os.close(w)
        w = None
        assert secoc.key_from_fd(r) == KEY
    finally:
        os.close(r)
        if w is not None:
            os.close(w)


def test_key_from_fd_refuses_a_longer_key_instead_of_cutting_it():
    r, w = os.pipe()
    os.write(w, KEY + b"xy")  # 18 bytes
    os.close(w)
    try:
        with pytest.raises(secoc.KeyFileError, match="more than 16 bytes"):
            secoc.key_from_fd(r)
    finally:
        os.close(r)


def test_key_from_fd_has_the_key_files_checks(tmp_path):
    path = tmp_path / "key"
    path.write_bytes(KEY)
    path.chmod(0o644)
    fd = os.open(path, os.O_RDONLY)
    try:
        with pytest.raises(secoc.KeyFileError, match="group or others may read"):
            secoc.key_from_fd(fd)
    finally:
        os.close(fd)
    path.chmod(0o600)
    fd = os.open(path, os.O_RDONLY)
    try:
        assert secoc.key_from_fd(fd) == KEY
    finally:
        os.close(fd)
    sock = socket.socket()
    try:
        with pytest.raises(secoc.KeyFileError, match="not a pipe or a regular file"):
            secoc.key_from_fd(sock.fileno())
    finally:
        sock.close()


def test_key_from_fd_refuses_a_short_key():
    r, w = os.pipe()
    os.write(w, KEY[:10])
    os.close(w)
    try:
        with pytest.raises(secoc.KeyFileError, match="after 10 of 16"):
            secoc.key_from_fd(r)
    finally:
        os.close(r)


def test_a_child_gets_the_key_through_an_inherited_pipe():
    """The launcher's way: the key is neither on the command line nor in the environment."""
    key = secoc.new_key()
    r, w = os.pipe()
    code = ("import sys; from dbc import secoc; "
            "print(secoc.key_from_fd(int(sys.argv[1])).hex())")
    try:
        child = subprocess.Popen([sys.executable, "-c", code, str(r)], pass_fds=(r,),
                                 stdout=subprocess.PIPE, text=True)
        os.close(r)
        secoc.send_key(w, key)
        os.close(w)
        out, _ = child.communicate(timeout=60)
    finally:
        for fd in (r, w):
            try:
                os.close(fd)
            except OSError:
                pass
    assert child.returncode == 0 and out.strip() == key.hex()
    assert key.hex() not in " ".join(child.args)
