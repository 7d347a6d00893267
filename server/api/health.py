"""``GET /v1/health`` and ``GET /v1/robot``: is it alive, and what is it."""

from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Query

from protocol.kinematics import JOINT_NAMES
from protocol.messages import Health, JointInfo, LimbInfo, RobotInfo
from server.api.deps import ControllerDep, SettingsDep
from server.controller import LOOP_STATS_TICKS

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
async def health(controller: ControllerDep, settings: SettingsDep,
                 ticks: Annotated[int, Query(ge=1, le=LOOP_STATS_TICKS,
                                             description="how many recent ticks the loop "
                                             "figures cover")] = LOOP_STATS_TICKS) -> Health:
    """Status (with what is faulted: joints and the wheeled base, as their own routes report
    them), mode and uptime, and the control loop's tick periods (its jitter; with
    ``realtime = false`` they are the time a tick takes). ``degraded``: the p99 of the tick
    periods over the last 1000 ticks exceeds 5 control periods (50 ms at 100 Hz)."""
    view = controller.health()
    ticks, p50, p99, worst = controller.loop_stats(ticks)
    return Health(status=view.status, faults=view.faults, mode=settings.avatar.mode,
                  uptime_s=time.time() - controller.start_wall_s,
                  control_time_s=view.t_s, control_steps=view.step,
                  estopped=view.estopped, control_period_target_s=controller.dt_s,
                  control_period_p50_s=p50, control_period_p99_s=p99,
                  control_period_max_s=worst, control_period_ticks=ticks)


@router.get("/robot", response_model=RobotInfo)
async def robot(settings: SettingsDep) -> RobotInfo:
    """Limb geometry, joints with their limits and speeds, mode and rates (SI units)."""
    limb = settings.limb_model()
    home = settings.home()
    joints = [
        JointInfo(name=name, index=i, lower_rad=j.limits_rad[0], upper_rad=j.limits_rad[1],
                  max_speed_rad_s=j.max_speed_rad_s, home_rad=home[i])
        for i, (name, j) in enumerate(settings.joints.items())
    ]
    assert [j.name for j in joints] == list(JOINT_NAMES)
    a = settings.avatar
    return RobotInfo(
        mode=a.mode,
        limb=LimbInfo(upper_arm_m=limb.upper_arm, forearm_m=limb.forearm, foil_m=limb.foil,
                      reach_min_m=limb.reach_min, reach_max_m=limb.reach_max),
        joints=joints, control_rate_hz=a.control_rate_hz, telemetry_rate_hz=a.telemetry_rate_hz,
        realtime=a.realtime, watchdog_timeout_s=a.watchdog_timeout_s,
        shoulder_height_m=a.shoulder_height_m)
