"""The servo-bus emulator's framing, checked against the protocol documents' examples and
against dynamixel-sdk itself."""

from __future__ import annotations

from collections.abc import Iterator

import dynamixel_sdk as sdk
import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from tests.server.dxl_emulator import (
    INST_WRITE,
    DxlBusEmulator,
    checksum1,
    crc16,
    packet1,
    packet2,
    stuff,
    unstuff,
)


def test_framing_matches_the_protocol_examples() -> None:
    # e-manual, protocol 1.0: PING to id 1 is FF FF 01 02 01 FB
    assert packet1(1, 0x01) == bytes.fromhex("ffff010201fb")
    assert checksum1(bytes([1, 2, 1])) == 0xFB
    # e-manual, protocol 2.0: PING to id 1 is FF FF FD 00 01 03 00 01 19 4E
    assert packet2(1, 0x01) == bytes.fromhex("fffffd000103000119 4e".replace(" ", ""))


@given(st.binary(max_size=64))
def test_crc16_agrees_with_the_sdk(data: bytes) -> None:
    ph = sdk.Protocol2PacketHandler()
    assert crc16(data) == ph.updateCRC(0, list(data), len(data))


@given(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x55]), max_size=40).map(bytes))
def test_unstuff_inverts_stuff(body: bytes) -> None:
    stuffed = stuff(body)
    assert unstuff(stuffed) == body
    assert b"\xff\xff\xfd" not in stuffed.replace(b"\xff\xff\xfd\xfd", b"")


@pytest.fixture
def xm_emulator() -> Iterator[DxlBusEmulator]:
    emu = DxlBusEmulator(2.0, {1: "XM430-W350"})
    yield emu
    emu.close()


@pytest.fixture
def sdk_port(xm_emulator: DxlBusEmulator) -> Iterator[sdk.PortHandler]:
    port = sdk.PortHandler(xm_emulator.port)
    assert port.openPort()
    yield port
    port.closePort()


def test_sdk_unstuffs_a_reply_that_needed_stuffing(xm_emulator: DxlBusEmulator,
                                                   sdk_port: sdk.PortHandler) -> None:
    xm_emulator.poke(1, 200, 4, int.from_bytes(b"\xff\xff\xfd\x07", "little"))
    ph = sdk.PacketHandler(2.0)
    data, result, error = ph.readTxRx(sdk_port, 1, 200, 4)
    assert (result, error) == (sdk.COMM_SUCCESS, 0)
    assert bytes(data) == b"\xff\xff\xfd\x07"


def test_stuffed_instruction_is_unstuffed_and_bad_crc_answered(
        xm_emulator: DxlBusEmulator) -> None:
    # the SDK does not stuff what it sends: send a stuffed WRITE by hand
    with serial.Serial(xm_emulator.port, 1000000, timeout=0.5) as ser:
        ser.write(packet2(1, INST_WRITE, bytes([200, 0]) + b"\xff\xff\xfd\x01"))
        reply = ser.read(11)
        assert reply[8] == 0  # status packet, no error
        assert xm_emulator.register(1, 200, 4) == int.from_bytes(b"\xff\xff\xfd\x01", "little")
        bad = bytearray(packet2(1, INST_WRITE, bytes([200, 0, 9])))
        bad[-1] ^= 1
        ser.write(bad)
        reply = ser.read(11)
        assert reply[8] == 3  # CRC error number
    assert xm_emulator.register(1, 200, 1) == 0xFF  # the bad packet was not executed


def test_protocol1_bad_checksum_is_answered_with_the_checksum_bit() -> None:
    with DxlBusEmulator(1.0, {7: "MX-28"}) as emu, \
            serial.Serial(emu.port, 1000000, timeout=0.5) as ser:
        bad = bytearray(packet1(7, 0x01))
        bad[-1] ^= 1
        ser.write(bad)
        assert ser.read(6) == packet1(7, 16)


def test_protocol1_ax12_ignores_bulk_read() -> None:
    with DxlBusEmulator(1.0, {1: "MX-28", 2: "AX-12"}) as emu:
        port = sdk.PortHandler(emu.port)
        assert port.openPort()
        ph = sdk.PacketHandler(1.0)
        assert ph.bulkReadTx(port, [2, 1, 36, 2, 2, 36], 6) == sdk.COMM_SUCCESS
        data, result, _ = ph.readRx(port, 1, 2)
        assert result == sdk.COMM_SUCCESS and len(data) == 2
        _, result, _ = ph.readRx(port, 2, 2)
        assert result == sdk.COMM_RX_TIMEOUT
        port.closePort()


def test_malformed_instruction_is_answered_with_a_length_error(
        xm_emulator: DxlBusEmulator, sdk_port: sdk.PortHandler) -> None:
    # a READ with one parameter byte instead of four
    sdk_port.writePort(packet2(1, 0x02, bytes([132])))
    sdk_port.setPacketTimeout(11)
    ph = sdk.PacketHandler(2.0)
    reply, result = ph.rxPacket(sdk_port, False)
    assert result == sdk.COMM_SUCCESS and reply[8] == 5  # data length error
    assert xm_emulator.stats.bad_packets == 1
    model, result, _ = ph.ping(sdk_port, 1)
    assert (model, result) == (1020, sdk.COMM_SUCCESS)
