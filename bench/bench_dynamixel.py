"""Dynamixel layer: control-loop rate and command-to-telemetry latency on the emulated bus.

One cycle = ``write_goals`` (one Sync Write of three servos) + ``read_state`` (protocol 2.0:
one Sync Read; 1.0: one Bulk Read of the two MX-28 and a single Read of the AX-12). Baseline:
the same transactions made with bare dynamixel-sdk calls, without decoding or fault handling.

The emulator is ``tests/server/dxl_emulator.py`` on a pseudo-terminal, in this process: a pty
has no baud-rate timing, so the figures measure software (SDK, driver, emulator, kernel), not
the wire. The wire time of the same bytes at 1 Mbps is printed next to them.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import dynamixel_sdk as sdk

from server.backends.dynamixel.bus import DynamixelBus
from tests.server.conftest import dxl_settings_for, emulator_for
from tests.server.dxl_emulator import DxlBusEmulator

DURATION_S = 1.5
LATENCY_TRIALS = 40
BAUD = 1_000_000


def _goals(i: int) -> dict[str, float]:
    a = 0.2 if i % 2 else -0.2
    return {"shoulder": -0.6 + a, "elbow": 2.2 + a, "wrist": 0.3 + a}


def _driver_rate(bus: DynamixelBus, emu: DxlBusEmulator) -> tuple[float, float]:
    """(cycles/s, wire bytes per cycle)."""
    b0 = emu.stats.bytes_in + emu.stats.bytes_out
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < DURATION_S:
        bus.write_goals(_goals(n))
        bus.read_state()
        n += 1
    dt = time.perf_counter() - t0
    return n / dt, (emu.stats.bytes_in + emu.stats.bytes_out - b0) / n


def _sdk_rate(emu: DxlBusEmulator, protocol: float) -> float:
    """Bare SDK: the same Sync Write and reads, nothing decoded."""
    port: Any = sdk.PortHandler(emu.port)
    port.setBaudRate(BAUD)
    ph: Any = sdk.PacketHandler(protocol)
    ids = [51, 54, 55]
    if protocol == 2.0:
        write = sdk.GroupSyncWrite(port, ph, 112, 8)
        read = sdk.GroupSyncRead(port, ph, 126, 21)
        for i in ids:
            write.addParam(i, [100, 0, 0, 0, 0, 8, 0, 0])
            read.addParam(i)
    else:
        write = sdk.GroupSyncWrite(port, ph, 30, 4)
        for i in ids:
            write.addParam(i, [0, 8, 100, 0])
        bulk = sdk.GroupBulkRead(port, ph)
        for i in ids[:2]:
            bulk.addParam(i, 36, 8)
        bulk.makeParam()
    n, t0 = 0, time.perf_counter()
    try:
        while time.perf_counter() - t0 < DURATION_S:
            write.txPacket()
            if protocol == 2.0:
                read.txRxPacket()
            else:
                ph.bulkReadTx(port, bulk.param, 6)
                bulk.rxPacket()
                ph.readTxRx(port, 55, 36, 8)
            n += 1
        return n / (time.perf_counter() - t0)
    finally:
        port.closePort()


def _latency(bus: DynamixelBus) -> list[float]:
    """Seconds from write_goals of a new goal until read_state shows the servo moving to it."""
    out = []
    for i in range(LATENCY_TRIALS):
        start = bus.read_state()["shoulder"].position_rad or 0.0
        goal = -0.6 + (0.3 if i % 2 else -0.3)
        if abs(goal - start) < 0.05:
            goal = -0.6
        t0 = time.perf_counter()
        bus.write_goals({"shoulder": goal})
        while True:
            s = bus.read_state()["shoulder"]
            v = s.velocity_rad_s or 0.0
            if v != 0 and (v > 0) == (goal > start):
                out.append(time.perf_counter() - t0)
                break
            if time.perf_counter() - t0 > 1.0:
                out.append(float("nan"))
                break
        time.sleep(0.02)
    return out


def main() -> None:
    print("emulated bus on a pseudo-terminal, emulator in this process: the pty has no "
          "baud-rate timing (bytes cross at kernel speed)")
    for protocol in (1.0, 2.0):
        settings0 = dxl_settings_for(protocol)
        with emulator_for(settings0) as emu:
            bus = DynamixelBus(dxl_settings_for(protocol, emu.port))
            bus.open()
            try:
                for name in bus.joint_names:
                    bus.set_torque(name, True)
                rate, nbytes = _driver_rate(bus, emu)
                lat = _latency(bus)
            finally:
                bus.close()
            base = _sdk_rate(emu, protocol)
        wire_ms = nbytes * 10 / BAUD * 1000  # 10 bits per byte (8N1)
        ok = sorted(x for x in lat if x == x)
        models = "MX-28, MX-28, AX-12" if protocol == 1.0 else "3 x XM430-W350"
        print(f"protocol {protocol} ({models}), 1 Mbps setting:")
        print(f"  driver  write_goals + read_state: {rate:8.0f} cycles/s")
        print(f"  bare SDK, same transactions:      {base:8.0f} cycles/s "
              f"(driver/SDK = {rate / base:.2f})")
        print(f"  bytes on the bus per cycle: {nbytes:.0f} -> {wire_ms:.2f} ms of wire time at "
              f"1 Mbps (a real bus tops out near {1000 / wire_ms:.0f} cycles/s before return "
              "delays and USB latency)")
        if ok:
            print(f"  command-to-telemetry latency over {len(ok)} moves: median "
                  f"{statistics.median(ok) * 1e3:.2f} ms, max {ok[-1] * 1e3:.2f} ms "
                  f"({len(lat) - len(ok)} never seen)")
