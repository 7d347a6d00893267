"""P2OS/ARCOS framing: the packets between a client and a Pioneer's controller.

No I/O here: encoding, checksums, a stream parser and the standard SIP. Shared by the driver
(:mod:`server.base.pioneer`) — the test suite's emulator has its own implementation.

A packet is ``0xFA 0xFB``, a byte count (the payload plus the 2 checksum bytes), the payload,
and a 16-bit checksum sent high byte first. Client commands: the command number, then an
optional argument: a type byte (``0x3B`` positive int, ``0x1B`` negative int — the argument is
its absolute value —, ``0x2B`` string) and the int as 2 bytes, little endian. The checksum
(Player's ``P2OSPacket::CalcChkSum``): the payload's bytes taken in pairs as big-endian 16-bit
words, summed modulo 2¹⁶, and an odd last byte XORed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

HEADER = b"\xfa\xfb"
ARG_INT, ARG_NEGINT, ARG_STR = 0x3B, 0x1B, 0x2B

# client command numbers (ARCOS)
PULSE = SYNC0 = 0
OPEN = SYNC1 = 1
CLOSE = SYNC2 = 2
ENABLE = 4
SETA = 5  # translational acceleration, mm/s² (negative: deceleration)
SETV = 6  # maximum translational speed, mm/s
MOVE = 8  # travel this far, mm
VEL = 11  # translational velocity, mm/s
STOP = 29

# odometry of a Pioneer 3DX (Player's p2os robot parameters): 1 mm a count, 2π/4096 rad a
# count, 1 mm/s a count; positions wrap every 4096 counts
ANGLE_RAD = 2 * math.pi / 4096
POSITION_WRAP = 4096


def checksum(payload: bytes) -> int:
    c = 0
    n = len(payload)
    for i in range(0, n - 1, 2):
        c = (c + ((payload[i] << 8) | payload[i + 1])) & 0xFFFF
    if n % 2:
        c ^= payload[-1]
    return c


def packet(payload: bytes) -> bytes:
    if len(payload) > 200:
        raise ValueError(f"payload: {len(payload)} bytes, a packet holds at most 200")
    c = checksum(payload)
    return HEADER + bytes([len(payload) + 2]) + payload + bytes([c >> 8, c & 0xFF])


def command(number: int, arg: int | None = None) -> bytes:
    """A client command packet, with an optional int argument (−32767 … 32767)."""
    if arg is None:
        return packet(bytes([number]))
    if not -32767 <= arg <= 32767:
        raise ValueError(f"arg: {arg} does not fit a P2OS int (|arg| ≤ 32767)")
    kind = ARG_INT if arg >= 0 else ARG_NEGINT
    return packet(bytes([number, kind]) + abs(arg).to_bytes(2, "little"))


class Parser:
    """Bytes in, payloads out: finds the header, checks the count and the checksum; on a bad
    checksum drops one byte and hunts for the next header."""

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.bad = 0  # packets dropped for their checksum

    def feed(self, data: bytes) -> list[bytes]:
        self.buffer += data
        out: list[bytes] = []
        while True:
            start = self.buffer.find(HEADER)
            if start < 0:
                del self.buffer[:-1]  # keep a trailing 0xFA
                return out
            del self.buffer[:start]
            if len(self.buffer) < 3:
                return out
            count = self.buffer[2]
            if count < 3:
                del self.buffer[:2]
                continue
            if len(self.buffer) < 3 + count:
                return out
            payload = bytes(self.buffer[3:1 + count])
            got = (self.buffer[1 + count] << 8) | self.buffer[2 + count]
            if got != checksum(payload):
                self.bad += 1
                del self.buffer[:1]
                continue
            del self.buffer[:3 + count]
            out.append(payload)


@dataclass(frozen=True)
class Sip:
    """The fields of a standard SIP this driver uses (type 0x32 stopped, 0x33 moving)."""

    moving: bool
    x_raw: int  # mm, modulo 4096
    y_raw: int
    heading_rad: float
    left_mm_s: int
    right_mm_s: int
    battery_v: float
    stall: int

    @property
    def velocity_m_s(self) -> float:
        return (self.left_mm_s + self.right_mm_s) / 2000.0


def parse_sip(payload: bytes) -> Sip | None:
    """The standard SIP in ``payload``, or None if it is another packet (or too short).

    Layout after the type byte (Player's ``SIP::ParseStandard``): xpos, ypos (uint16, 15 bits
    used, modulo 4096), th (int16, 2π/4096 rad), lvel, rvel (int16, mm/s), battery (uint8,
    0.1 V), stall and bumpers (uint16), then fields this driver does not read."""
    if len(payload) < 14 or payload[0] & 0xF0 != 0x30:
        return None

    def u16(i: int) -> int:
        return payload[i] | (payload[i + 1] << 8)

    def s16(i: int) -> int:
        v = u16(i)
        return v - 0x10000 if v & 0x8000 else v

    return Sip(moving=payload[0] == 0x33, x_raw=(u16(1) & 0xEFFF) % POSITION_WRAP,
               y_raw=(u16(3) & 0xEFFF) % POSITION_WRAP, heading_rad=s16(5) * ANGLE_RAD,
               left_mm_s=s16(7), right_mm_s=s16(9), battery_v=payload[11] / 10.0,
               stall=u16(12))


def position_change(old: int, new: int) -> int:
    """The change of a wrapped position (mm), assuming less than half a wrap between SIPs."""
    d = (new - old) % POSITION_WRAP
    return d - POSITION_WRAP if d > POSITION_WRAP // 2 else d
