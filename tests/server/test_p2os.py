"""P2OS/ARCOS framing (server/base/p2os.py): packets, checksums, the parser, the SIP."""

from __future__ import annotations

import pytest

from server.base import p2os


def test_packets_match_the_protocols_examples() -> None:
    # SYNC0 and ENABLE 1 as the Pioneer manuals print them
    assert p2os.command(p2os.SYNC0) == bytes.fromhex("fafb03000000")
    assert p2os.command(p2os.ENABLE, 1) == bytes.fromhex("fafb06043b0100053b")
    # a negative argument: type 0x1B and the absolute value
    vel = p2os.command(p2os.VEL, -300)
    assert vel[3:7] == bytes([11, 0x1B, 0x2C, 0x01])
    # an odd payload: its last byte is XORed into the sum of the words
    assert p2os.checksum(bytes([0x12, 0x34, 0x56])) == 0x1234 ^ 0x56


def test_the_parser_resyncs_after_noise_and_a_bad_checksum() -> None:
    good = p2os.command(p2os.MOVE, 150)
    bad = bytearray(p2os.command(p2os.VEL, 100))
    bad[-1] ^= 0xFF
    parser = p2os.Parser()
    payloads = parser.feed(b"\x00\xfa" + bytes(bad) + good[:4])
    assert payloads == [] and parser.bad == 1
    assert parser.feed(good[4:]) == [good[3:-2]]


def test_sip_fields_and_wrapped_positions() -> None:
    payload = (bytes([0x33]) + (4000).to_bytes(2, "little") + (0).to_bytes(2, "little")
               + (1024).to_bytes(2, "little") + (-200 & 0xFFFF).to_bytes(2, "little")
               + (-200 & 0xFFFF).to_bytes(2, "little") + bytes([125]) + bytes(2))
    sip = p2os.parse_sip(payload)
    assert sip is not None and sip.moving
    assert sip.heading_rad == pytest.approx(1024 * 2 * 3.141592653589793 / 4096)
    assert sip.velocity_m_s == pytest.approx(-0.2) and sip.battery_v == 12.5
    assert p2os.position_change(4000, 10) == 106  # across the wrap at 4096 mm
    assert p2os.position_change(10, 4000) == -106
    assert p2os.parse_sip(b"\x02name") is None
