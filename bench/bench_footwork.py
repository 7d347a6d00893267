"""Footwork on the Avatar: how closely the base follows a scenario's footwork on the scene clock.

Starts ``avatar-server`` with ``config/virtual.toml`` (real time, 100 Hz control, the virtual
base at 0.5 m/s² ramps) as its own process, plans ``config/scenarios/advance-riposte.yaml``
once (every cell of D1), and executes the chain ``RUNS`` times each way, alternating: with each
base command sent early by the measured command latency (what ``brain run`` does) and, as the
baseline, sent on time. Each run starts with the base 5 cm off the scenario's start (the run
brings it back). Per run it prints the outcome, the Avatar's parry and hit times, the base's
travel, its largest distance from the script over the telemetry frames and the lag (the time
shift that best lays the base's positions onto the script; :class:`brain.run.FootworkReport`).
Figures are printed, never asserted.
"""

from __future__ import annotations

import time

import numpy as np

from bench.bench_server import REPO, _serve
from brain.client import AvatarClient
from brain.run import command_latency, execute
from brain.strategy import parry_riposte
from protocol.scenario import load_scenario

RUNS = 4
SCENARIO = REPO / "config" / "scenarios" / "advance-riposte.yaml"


def main() -> None:
    s = load_scenario(SCENARIO)
    server = ["avatar-server", "--settings", str(REPO / "config" / "virtual.toml")]
    with _serve([str(REPO / ".venv" / "bin" / server[0]), *server[1:]], "/v1/health") as url, \
            AvatarClient(url) as c:
        speeds = tuple(j.max_speed_rad_s for j in c.robot().joints)
        t = time.perf_counter()
        plan = parry_riposte(s, joint_speed_limits=(speeds[0], speeds[1], speeds[2]))
        assert plan.trajectory is not None, "no executable chain"
        print(f"advance-riposte, r = K = {s.lattice.r}: planned in "
              f"{time.perf_counter() - t:.1f} s; parry planned at "
              f"{plan.trajectory.parry_time_s:.3f} s, hit at {plan.trajectory.hit_time_s:.3f} s")
        lags: dict[str, list[float]] = {"measured lead": [], "no lead": []}
        devs: dict[str, list[float]] = {"measured lead": [], "no lead": []}
        for lead in [None, 0.0] * RUNS:
            name = "measured lead" if lead is None else "no lead"
            c.base_move(-0.05 - c.base().position_m)  # 5 cm behind the start
            while c.base().moving:
                time.sleep(0.05)
            rtt = command_latency(c)
            o = execute(c, s, plan.trajectory, footwork_lead_s=lead)
            f = o.footwork
            assert f is not None and f.lag_s is not None and f.max_deviation_m is not None
            lags[name].append(f.lag_s)
            devs[name].append(f.max_deviation_m)
            parry = f"{o.parry.t_s:.3f}" if o.parry else "-"
            hit = f"{o.hit.t_s:.3f}" if o.hit else "-"
            print(f"  {name:13s} (latency {rtt * 1e3:4.1f} ms): ok {o.ok!s:5s} parry {parry} s "
                  f"hit {hit} s; travelled {f.travelled_m:+.4f} m of {f.planned_m:+.4f} m; "
                  f"at most {f.max_deviation_m * 1e3:.1f} mm off (bound {f.bound_m * 1e3:.1f} "
                  f"mm), lag {f.lag_s * 1e3:+.1f} ms")
        for name in lags:
            lag, dev = np.array(lags[name]) * 1e3, np.array(devs[name]) * 1e3
            print(f"{name:13s}: lag {lag.min():+.1f} … {lag.max():+.1f} ms, largest distance "
                  f"from the script {dev.min():.1f} … {dev.max():.1f} mm")


if __name__ == "__main__":
    main()
