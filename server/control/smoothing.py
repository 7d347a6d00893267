"""Jerk-limited goals between ticks: an online trajectory generator (ruckig) before the clamp.

Without it, the safety clamp (:meth:`server.control.motion.MotionSupervisor.next_goal`)
bounds each goal to the joint limits and to one period's speed limit from the last one: the
goal's velocity may jump from 0 to the speed limit in one tick. A servo that follows its goal
with its own position loop (Dynamixel) then sees an unbounded acceleration and jerk at every
corner of a streamed trajectory and at every new command.

With every joint's ``max_acceleration_rad_s2`` and ``max_jerk_rad_s3`` set in the settings,
each tick asks ruckig (Berscheid & Kröger, "Jerk-limited real-time trajectory generation with
arbitrary target states", RSS 2021) for the next state of a jerk-limited motion of the goal
(position, velocity and acceleration) through its *velocity* interface: the velocity asked
for is the reference's own (its last step over the period: feed-forward, so a reference at a
steady speed is tracked with no lag) plus ``POSITION_GAIN_PER_S`` times the goal's lag behind
it (feedback, so the goal converges onto the reference and stays there), within the speed
limit and never faster than the joint can brake to rest before its position limit.

Why not ruckig's position interface, with the reference's position and velocity as the target
state: a reference one tick ahead that moves fast cannot be reached at its velocity within the
acceleration limit without first *backing up* to gather speed; measured, a shoulder move
at 6 rad/s (acceleration 40 rad/s², jerk 800 rad/s³) drove the goal 0.18 rad the wrong way
first. With a position target at rest instead, the goal lags a moving reference by its braking
distance (v²/2a: 0.45 rad at 6 rad/s). The gain of 5 /s was chosen by measurement (1-rad step
and a 6 rad/s ramp at the limits above): 0.9 mrad of overshoot at the end of the ramp, none on
the step; 10 /s overshot 56 mrad on the ramp, 20 /s 355 mrad.

The clamp still runs after it: nothing a client sends, and nothing the generator does, moves
a goal past the limits or the speed limit; where the clamp changes a goal, the generator
restarts from the clamped one.

What is not smoothed: a halt (the emergency stop, an abort, a fault) sets the goal to where the
joints are and restarts the generator at rest there. A stop is a stop (the servo's own loop
decelerates), never a braking trajectory that keeps the arm moving.

The price is lag where the reference accelerates faster than the limits allow: a move at
6 rad/s from rest (its velocity a step) is trailed by up to 0.6 rad at 40 rad/s² and
800 rad/s³ (v²/2a and the jerk's ramps), caught up at the rate of the gain afterwards. The
brain's plans, whose timing is the contact's, should then respect the same limits.
Off by default (both keys absent): the plans of the brain assume the clamp's behaviour.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig

FloatArray = NDArray[np.float64]

POSITION_GAIN_PER_S = 5.0
"""The feedback on the goal's lag behind the reference, 1/s (module docstring)."""
ARRIVED_RAD = 1e-7
"""A goal this close to a reference at rest, itself nearly at rest, is put on it exactly."""


class JerkLimiter:
    """The generator's state for the three joints; ``step`` gives the next tick's goal.

    Args:
        dt_s: the control period, s.
        lower, upper: ``(3,)`` joint limits, rad.
        max_speed: ``(3,)`` rad/s; max_acceleration ``(3,)`` rad/s²; max_jerk ``(3,)`` rad/s³.
        position: ``(3,)`` where the goal starts, rad (at rest).
    """

    def __init__(self, dt_s: float, lower: FloatArray, upper: FloatArray,
                 max_speed: FloatArray, max_acceleration: FloatArray, max_jerk: FloatArray,
                 position: FloatArray) -> None:
        n = len(position)
        self.dt_s = dt_s
        self.lower = np.asarray(lower, dtype=np.float64)
        self.upper = np.asarray(upper, dtype=np.float64)
        self.max_speed = np.asarray(max_speed, dtype=np.float64)
        self.max_acceleration = np.asarray(max_acceleration, dtype=np.float64)
        self._otg = Ruckig(n, dt_s)
        self._in = InputParameter(n)
        self._out = OutputParameter(n)
        self._in.control_interface = ControlInterface.Velocity
        self._in.max_velocity = self.max_speed.tolist()
        self._in.max_acceleration = self.max_acceleration.tolist()
        self.max_jerk = np.asarray(max_jerk, dtype=np.float64)
        self._in.max_jerk = self.max_jerk.tolist()
        self.errors = 0  # ticks at which ruckig refused the input (the clamp alone ran)
        self._last_target: FloatArray | None = None
        self.reset(position)

    @property
    def position(self) -> FloatArray:
        return np.array(self._in.current_position, dtype=np.float64)

    @property
    def velocity(self) -> FloatArray:
        return np.array(self._in.current_velocity, dtype=np.float64)

    @property
    def acceleration(self) -> FloatArray:
        return np.array(self._in.current_acceleration, dtype=np.float64)

    def reset(self, position: FloatArray) -> None:
        """At rest at ``position`` (a halt, torque on again, the start)."""
        self._in.current_position = [float(v) for v in position]
        self._in.current_velocity = [0.0] * len(position)
        self._in.current_acceleration = [0.0] * len(position)
        self._last_target = None

    def step(self, target: FloatArray) -> FloatArray:
        """The next goal towards ``target`` (``(3,)`` rad, inside the limits), one period on."""
        target = np.asarray(target, dtype=np.float64)
        q = self.position
        if self._last_target is None:
            feed_forward = np.zeros_like(target)
        else:
            feed_forward = (target - self._last_target) / self.dt_s
        self._last_target = target.copy()
        if (not feed_forward.any() and np.abs(target - q).max() < ARRIVED_RAD
                and np.abs(self.velocity).max() < ARRIVED_RAD / self.dt_s):
            # arrived: exactly on a reference at rest (a joint move ends when its goal equals
            # its target: MotionSupervisor.end_moves)
            self.reset(target)
            self._last_target = target.copy()
            return target.copy()
        # the lag is judged against where the feed-forward alone puts the goal at the end of
        # the tick (against q itself, the goal would settle one tick ahead of the reference)
        wanted = feed_forward + POSITION_GAIN_PER_S * (target - (q + feed_forward * self.dt_s))
        # never faster than the joint can brake to rest before a limit (the clamp would stop
        # it there in one tick otherwise)
        wanted = np.clip(wanted, -np.minimum(self.max_speed, self._braking_speed(q - self.lower)),
                         np.minimum(self.max_speed, self._braking_speed(self.upper - q)))
        self._in.target_velocity = wanted.tolist()
        self._in.target_acceleration = [0.0] * len(target)
        result = self._otg.update(self._in, self._out)
        if result not in (Result.Working, Result.Finished):
            self.errors += 1
            return target  # the clamp alone acts; sync() restarts from where it puts the goal
        self._out.pass_to_input(self._in)
        return np.array(self._out.new_position, dtype=np.float64)

    def _braking_speed(self, room: FloatArray) -> FloatArray:
        """The highest speed, rad/s, from which the joint stops within ``room`` rad: braking
        at the acceleration limit A, after turning its acceleration from +A to −A at the jerk
        limit J (2A/J) and two ticks' delay, a distance of v²/2A + v·(2A/J + 2·dt), solved for
        v. (With A/J + dt alone a reference running into a limit at 6 rad/s took the goal
        63 mrad past it, which the clamp then stopped in one tick.)"""
        a = self.max_acceleration
        tau = 2 * a / self.max_jerk + 2 * self.dt_s
        return a * (np.sqrt(tau**2 + 2 * np.maximum(room, 0.0) / a) - tau)

    def sync(self, goal: FloatArray, previous: FloatArray) -> None:
        """The clamp moved the goal elsewhere than the generator asked: restart from it, with
        the velocity of the step it made (and no acceleration)."""
        if np.array_equal(goal, self.position):
            return
        self._in.current_position = goal.tolist()
        self._in.current_velocity = ((goal - previous) / self.dt_s).tolist()
        self._in.current_acceleration = [0.0] * len(goal)
