"""MAVLink 2 signing (protocol/signing.py, FrameParser and Link): sign/verify, refusals, replays,
timestamps, key files. Frames are cross-checked against pymavlink's own signing code."""

import contextlib
import os
import stat
import uuid

import pytest

from protocol import mavlink_vamex as mv
from protocol import signing as S
from protocol.frames import FrameParser
from protocol.links import open_link

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
T0 = 1_700_000_000.0  # a Unix time for the fake clocks


def heartbeat():
    return mv.MAVLink_heartbeat_message(mv.MAV_TYPE_GCS, mv.MAV_AUTOPILOT_INVALID, 0, 0, mv.MAV_STATE_ACTIVE, 3)


def arm():
    return mv.MAVLink_command_long_message(1, 1, mv.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)


def pymavlink_signed(msg, key=KEY, timestamp=S.timestamp_from_unix(T0), link_id=0, src=(255, 190)) -> bytes:
    """A frame signed by pymavlink's packer (an implementation independent of our verifier)."""
    m = mv.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    m.signing.secret_key, m.signing.link_id, m.signing.sign_outgoing = key, link_id, True
    m.signing.timestamp = timestamp
    return msg.pack(m)


def fix_crc(frame: bytearray) -> bytearray:
    """Recompute the CRC of a signed frame after a payload byte was changed (so it still decodes)."""
    crc_extra = mv.mavlink_map[int.from_bytes(frame[7:10], "little")].crc_extra
    crc = mv.x25crc(bytes(frame[1:-15]) + bytes([crc_extra])).crc
    frame[-15:-13] = crc.to_bytes(2, "little")
    return frame


class Clock:
    def __init__(self, t=T0):
        self.t = t

    def __call__(self):
        return self.t


@contextlib.contextmanager
def pair():
    name = f"sign-{uuid.uuid4().hex}"
    a = open_link(f"loopback:{name}", source_system=255, source_component=190)
    b = open_link(f"loopback:{name}", source_system=1, source_component=1)
    try:
        yield a, b
    finally:
        a.close()
        b.close()


# --- timestamps -----------------------------------------------------------------------------------
def test_timestamp_units_and_epoch():
    assert S.timestamp_from_unix(1420070400.0) == 0                      # 2015-01-01 00:00 UTC
    assert S.timestamp_from_unix(1420070401.0) == 100_000                # 10 us units
    assert S.timestamp_from_unix(0.0) == 0                               # before 2015: clamped, not negative


def test_timestamps_increase_within_one_tick_and_when_the_clock_steps_back():
    clock = Clock()
    s = S.Signer(KEY, clock)
    ts = [s.next_timestamp() for _ in range(5)]                          # same 10 us tick
    assert ts == list(range(ts[0], ts[0] + 5)) and ts[0] == S.timestamp_from_unix(T0)
    clock.t -= 3600.0                                                    # NTP steps the clock back an hour
    assert s.next_timestamp() == ts[-1] + 1
    clock.t += 7200.0
    assert s.next_timestamp() == S.timestamp_from_unix(T0 + 3600.0)      # the wall clock again


def test_frames_of_one_send_carry_increasing_timestamps_and_pymavlink_accepts_them():
    with pair() as (a, b):
        a.enable_signing(S.Signer(KEY, Clock()), link_id=7)
        data = a.pack([heartbeat(), arm(), heartbeat()])
    from protocol.frames import split_frames

    frames = split_frames(data)
    stamps = [S.frame_timestamp(f) for f in frames]
    assert stamps == sorted(set(stamps)) and len(stamps) == 3
    assert all(f[2] & 0x01 and S.frame_stream(f) == (7, 255, 190) for f in frames)
    rx = mv.MAVLink(None)
    rx.signing.secret_key = KEY
    rx.signing.timestamp = stamps[0]
    msgs = [rx.decode(bytearray(f)) for f in frames]                     # raises on a bad signature
    assert all(m.get_signed() for m in msgs) and rx.signing.goodsig_count == 3


# --- verification (pure) --------------------------------------------------------------------------
def test_pymavlink_signed_frame_verifies_and_other_key_or_tampering_does_not():
    now = S.timestamp_from_unix(T0)
    frame = pymavlink_signed(arm())
    assert S.verify_frame(frame, KEY, {}, now) == S.OK
    assert S.verify_frame(frame, OTHER_KEY, {}, now) == S.BAD_SIGNATURE
    for i in (4, 12, len(frame) - 10, len(frame) - 1):                   # seq, payload, timestamp, signature
        bad = bytearray(frame)
        bad[i] ^= 0x01
        assert S.verify_frame(bad, KEY, {}, now) == S.BAD_SIGNATURE, i
    unsigned = arm().pack(mv.MAVLink(None, 255, 190))
    assert S.verify_frame(unsigned, KEY, {}, now) == S.UNSIGNED
    assert S.verify_frame(arm().pack(mv.MAVLink(None, 255, 190), force_mavlink1=True), KEY, {}, now) == S.UNSIGNED


def test_replays_and_old_new_streams_are_refused():
    now = S.timestamp_from_unix(T0)
    f1 = pymavlink_signed(arm(), timestamp=now)
    f2 = pymavlink_signed(arm(), timestamp=now + 1)
    s = S.Signer(KEY, Clock())
    assert [s.check(f) for f in (f1, f1, f2, f1, f2)] == [S.OK, S.REPLAYED, S.OK, S.REPLAYED, S.REPLAYED]
    # another stream (link id, system or component) has its own last timestamp
    assert s.check(pymavlink_signed(arm(), timestamp=now, link_id=1)) == S.OK
    assert s.check(pymavlink_signed(arm(), timestamp=now, src=(254, 190))) == S.OK
    # a new stream more than a minute behind our clock is a replay; within the minute it is not
    old = now - S.NEW_STREAM_MAX_AGE - 1
    assert s.check(pymavlink_signed(arm(), timestamp=old, src=(250, 1))) == S.REPLAYED
    assert s.check(pymavlink_signed(arm(), timestamp=old + 2, src=(251, 1))) == S.OK


def test_a_forged_future_frame_does_not_lock_the_sender_out():
    now = S.timestamp_from_unix(T0)
    s = S.Signer(KEY, Clock())
    assert s.check(pymavlink_signed(arm(), timestamp=now)) == S.OK
    forged = pymavlink_signed(arm(), key=OTHER_KEY, timestamp=now + 10**9)
    assert s.check(forged) == S.BAD_SIGNATURE
    assert s.check(pymavlink_signed(arm(), timestamp=now + 1)) == S.OK    # pymavlink's decode would refuse it
    # a correctly signed newer clock moves ours on (the spec), so our next frames are newer still
    assert s.check(pymavlink_signed(arm(), timestamp=now + 500_000)) == S.OK
    assert s.next_timestamp() == now + 500_001


# --- through a parser and a link ------------------------------------------------------------------
def test_link_round_trip_marks_messages_signed_and_counts():
    with pair() as (a, b):
        a.enable_signing(S.Signer(KEY), link_id=3)
        b.enable_signing(S.Signer(KEY), link_id=0)
        a.send_messages([heartbeat(), arm()])
        msgs = b.recv(1.0)
        assert [m.get_type() for m in msgs] == ["HEARTBEAT", "COMMAND_LONG"]
        assert all(m.get_signed() and m.get_link_id() == 3 for m in msgs)
        assert (b.stats.rx_signed, b.stats.rx_frames, b.stats.rx_refused) == (2, 2, 0)
        b.send_messages([heartbeat()])                                   # and the other way
        (hb,) = a.recv(1.0)
        assert hb.get_signed() and hb.get_link_id() == 0


def test_unsigned_frames_are_refused_unless_accepted_unsigned_wrong_key_and_replayed_ones_always():
    reads = {mv.MAVLINK_MSG_ID_HEARTBEAT}
    with pair() as (a, b):
        b.enable_signing(S.Signer(KEY), accept_unsigned=reads.__contains__)
        a.send_messages([heartbeat(), arm()])                            # a has no key
        (hb,) = b.recv(1.0)
        assert hb.get_type() == "HEARTBEAT" and not hb.get_signed()
        a.enable_signing(S.Signer(OTHER_KEY))
        a.send_messages([heartbeat(), arm()])                            # wrong key: not even the heartbeat
        assert b.recv(0.2) == []
        a.enable_signing(S.Signer(KEY))
        captured = a.send_messages([arm()])
        (cmd,) = b.recv(1.0)
        assert cmd.get_type() == "COMMAND_LONG" and cmd.get_signed()
        a.send(captured)                                                 # the same bytes again
        assert b.recv(0.2) == []
        st = b.stats
        assert (st.rx_unsigned, st.rx_bad_signature, st.rx_replayed, st.rx_signed) == (2, 2, 1, 1)
        assert st.rx_refused == 4 and st.rx_frames == 2 and st.rx_bad_crc == 0


def test_a_frame_captured_on_one_link_is_refused_on_another_with_the_same_signer():
    signer = S.Signer(KEY)
    with pair() as (a1, b1), pair() as (a2, b2):
        b1.enable_signing(signer, link_id=0)
        b2.enable_signing(signer, link_id=1)
        a1.enable_signing(S.Signer(KEY))
        captured = a1.send_messages([arm()])
        assert len(b1.recv(1.0)) == 1
        a2.send(captured)
        assert b2.recv(0.2) == [] and b2.stats.rx_replayed == 1 and b2.stats.rx_refused == 1


def test_a_tampered_frame_with_a_good_crc_is_a_bad_signature_and_with_a_bad_crc_is_corrupt():
    frame = bytearray(pymavlink_signed(arm(), timestamp=S.timestamp_from_unix(T0) + 5))
    frame[14] ^= 0x40                                                    # a payload byte (param2)
    p = FrameParser(mv.MAVLink(None), signing=S.LinkSigning(S.Signer(KEY)))
    assert p.feed(bytes(frame), end_of_datagram=True) == []
    assert p.counters.rx_bad_crc == 1 and p.counters.rx_bad_signature == 0
    assert p.feed(bytes(fix_crc(frame)), end_of_datagram=True) == []
    assert p.counters.rx_bad_signature == 1 and p.counters.rx_refused == 1


def test_without_a_key_signed_frames_are_read_but_not_marked_signed():
    p = FrameParser(mv.MAVLink(None))
    (m,) = p.feed(pymavlink_signed(heartbeat()), end_of_datagram=True)
    assert m.get_type() == "HEARTBEAT" and not m.get_signed() and m.get_header().incompat_flags & 0x01
    assert p.counters.rx_frames == 1 and p.counters.rx_signed == 0


def test_bad_link_id_is_refused():
    with pytest.raises(ValueError, match="0..255"):
        S.LinkSigning(S.Signer(KEY), link_id=256)


# --- key files ------------------------------------------------------------------------------------
def test_create_and_load_a_key_file(tmp_path):
    path = tmp_path / "gcs.key"
    key = S.create_key(path)
    assert len(key) == 32 and S.load_key(path) == key
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    text = path.read_text()
    assert text.count(key.hex()) == 1 and text.startswith("#")
    with pytest.raises(S.KeyFileError, match="exists; not overwritten"):
        S.create_key(path)
    assert S.load_key(path) == key
    os.chmod(path, 0o644)
    new = S.create_key(path, overwrite=True)
    assert new != key and stat.S_IMODE(path.stat().st_mode) == 0o600 and S.load_key(path) == new


@pytest.mark.parametrize("text, match", [
    ("", "no key in it"),
    ("# only a comment\n\n", "no key in it"),
    ("ab" * 31 + "a\n", "63 characters, expected 64"),
    ("zz" * 32 + "\n", "not hexadecimal"),
    ("ab" * 32 + " cd\n", "more than one word"),
    ("00" * 32 + "\n", "all-zero"),
])
def test_malformed_key_files_are_refused_with_the_reason(tmp_path, text, match):
    path = tmp_path / "k.key"
    path.write_text(text)
    os.chmod(path, 0o600)
    with pytest.raises(S.KeyFileError, match=match):
        S.load_key(path)


def test_comments_and_upper_case_are_allowed(tmp_path):
    path = tmp_path / "k.key"
    path.write_text(f"# vehicle 1\n\n  {KEY.hex().upper()}   # the key\n")
    os.chmod(path, 0o600)
    assert S.load_key(path) == KEY


def test_missing_unreadable_or_too_open_key_files_are_refused(tmp_path):
    with pytest.raises(S.KeyFileError, match="no such key file.*vamex-gcs keygen"):
        S.load_key(tmp_path / "missing.key")
    with pytest.raises(S.KeyFileError, match="not a regular file"):
        S.load_key(tmp_path)
    path = tmp_path / "open.key"
    path.write_text(KEY.hex() + "\n")
    for mode in (0o640, 0o604, 0o620):
        os.chmod(path, mode)
        with pytest.raises(S.KeyFileError, match=f"mode {mode:04o}.*chmod 600"):
            S.load_key(path)
    os.chmod(path, 0o400)
    assert S.load_key(path) == KEY
