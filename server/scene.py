"""The virtual scene: the scenario's opponent in PyBullet, its contacts with the limb, the camera.

Two parts:

* :class:`BulletScene` — PyBullet bodies for the opponent's body (a box), blade (a thin
  capsule) and the static obstacles, in the plane P (y = 0; scenario coordinates (x1, x2) m
  relative to the shoulder → world (x, z + shoulder height)). It is used by the control-loop
  thread only. The bodies are *kinematic ghosts*: placed at their scripted pose every tick
  (``resetBasePositionAndOrientation``) with collision response switched off against the limb,
  so that the opponent follows its script (a parry changes it through ``after_parry``, not
  through impulses) and the limb is not thrown about by an object of infinite mass. Contacts
  come from PyBullet's own query ``getClosestPoints`` at distance 0.
* :class:`SceneRunner` — the scene clock, the parry, the contact episodes and their
  classification (SPEC section 4). Thread-safe: the API starts the clock, the loop steps it.

Contact classes (the tip zone is the foil's last :data:`TIP_FRACTION`, a collision cylinder on
the ``tip`` link):

| contact | class |
| --- | --- |
| tip zone on the body | attack — the touched height and its lethality (the paper's balloon) |
| foil (any part) on the blade | defence, a parry: the scene switches to ``after_parry`` |
| blade on upper arm or forearm | hit on the subject |
| anything else (foil side or arm on the body, anything on an obstacle) | block |

One event per contact episode: an episode begins when a (class, link, object) contact appears
and ends once it has been absent for :data:`EPISODE_GAP_S` (control clock). Events carry the
scene time.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pybullet

from protocol.bodies import BLADE_RADIUS_M, OBSTACLE_RADIUS_M
from protocol.kinematics import Limb
from protocol.messages import (
    PUPPET_DELAY_S,
    PUPPET_LENGTH_TOLERANCE_M,
    PUPPET_REACH_M,
    PUPPET_SPEED_M_S,
    ContactEvent,
    ContactKind,
    OpponentObservation,
    PuppetStatus,
    SceneStatus,
)
from protocol.scenario import Scenario, SceneState, scene_at
from server.control.errors import (
    NotAPuppet,
    ObservationOutOfOrder,
    PuppetPoseRefused,
    SceneIsTheOpponent,
)

# The camera looks at the plane P from the side (−y), centred ahead of the shoulder.
CAMERA_DISTANCE_M = 2.2
CAMERA_TARGET_X_M = 0.45

TIP_FRACTION = 0.05
"""The tip zone: the last 5 % of the foil (the brain's ``brain.contact.TIP_FRACTION``)."""
POINT_BLADE_LENGTH_M = 0.1  # a point blade: the opponent's foil crossing P, along y
BODY_DEPTH_M = 0.3  # the body's thickness across P
EPISODE_GAP_S = 0.05
# Where an object out of P waits: far from everything.
PARKED = (0.0, 50.0, -50.0)

# PyBullet link indices of the limb (server/robot_model.py)
UPPER_ARM, FOREARM, FOIL, TIP = 0, 1, 2, 3
LINK_NAMES = {UPPER_ARM: "upper_arm", FOREARM: "forearm", FOIL: "foil", TIP: "foil"}
KINDS: dict[str, ContactKind] = {"attack": "attack", "defence": "defence", "hit": "hit",
                                 "block": "block"}


@dataclass(frozen=True)
class RawContact:
    """A contact PyBullet reported at one tick: the limb's link, the object, and the points in
    P (m) on the object's surface and on the limb (the deepest point of the overlap)."""

    link: int
    obj: str
    point_m: tuple[float, float]
    on_limb_m: tuple[float, float]


class BulletScene:
    """The PyBullet side of the scene (loop thread only); see the module docstring."""

    def __init__(self, client: int, robot: int, shoulder_height_m: float, limb: Limb) -> None:
        self.client = client
        self.robot = robot
        self.z0 = shoulder_height_m
        # the shoulder's world x (the wheeled base carries it along the piste): contacts are
        # reported relative to the shoulder like every point of P on the wire; the ghosts
        # stay in the piste's frame (scenario coordinates relative to the shoulder at rest)
        self.x0 = 0.0
        self.limb = limb
        self.bodies: dict[str, int] = {}
        self.blade_shape: str | None = None

    # -- bodies ----------------------------------------------------------------------------

    def load(self, scenario: Scenario) -> None:
        """Create the scenario's bodies (removing the previous scene's)."""
        self.clear()
        objs = scenario.objects
        c = self.client
        if objs.body is not None:
            b = objs.body
            half = [(b.x_m[1] - b.x_m[0]) / 2, BODY_DEPTH_M / 2, (b.y_m[1] - b.y_m[0]) / 2]
            self.bodies["body"] = self._ghost(
                pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half,
                                              physicsClientId=c),
                pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=half,
                                           rgbaColor=[0.9, 0.5, 0.6, 1], physicsClientId=c))
        if objs.blade is not None:
            pts = np.asarray(objs.blade.points_m, dtype=float)
            length = (POINT_BLADE_LENGTH_M if len(pts) == 1
                      else float(np.hypot(*(pts[1] - pts[0]))))
            self.blade_shape = "point" if len(pts) == 1 else "segment"
            self.bodies["blade"] = self._ghost(*self._capsule(length, [0.2, 0.8, 0.3, 1]))
        for i, o in enumerate(objs.obstacles):
            pts = np.asarray(o.points_m, dtype=float)
            name = f"obstacles[{i}]"
            if o.shape == "point":
                col = pybullet.createCollisionShape(pybullet.GEOM_SPHERE,
                                                    radius=OBSTACLE_RADIUS_M, physicsClientId=c)
                vis = pybullet.createVisualShape(pybullet.GEOM_SPHERE, radius=OBSTACLE_RADIUS_M,
                                                 rgbaColor=[0.5, 0.5, 0.5, 1], physicsClientId=c)
                self.bodies[name] = self._ghost(col, vis)
                self._place(name, pts[0], 0.0)
            elif o.shape == "segment":
                length = float(np.hypot(*(pts[1] - pts[0])))
                self.bodies[name] = self._ghost(*self._capsule(length, [0.5, 0.5, 0.5, 1]))
                self._place_segment(name, pts)
            else:
                lo, hi = pts.min(axis=0), pts.max(axis=0)
                half = [(hi[0] - lo[0]) / 2, BODY_DEPTH_M / 2, (hi[1] - lo[1]) / 2]
                col = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half,
                                                    physicsClientId=c)
                vis = pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=half,
                                                 rgbaColor=[0.5, 0.5, 0.5, 1], physicsClientId=c)
                self.bodies[name] = self._ghost(col, vis)
                self._place(name, (lo + hi) / 2, 0.0)

    def clear(self) -> None:
        for body in self.bodies.values():
            pybullet.removeBody(body, physicsClientId=self.client)
        self.bodies.clear()
        self.blade_shape = None

    def pose(self, state: SceneState) -> None:
        """Put the moving objects where the script has them (obstacles never move)."""
        if "body" in self.bodies:
            if state.body is None:
                self._park("body")
            else:
                x0, x1, y0, y1 = state.body
                self._place("body", np.array([(x0 + x1) / 2, (y0 + y1) / 2]), 0.0)
        if "blade" in self.bodies:
            if state.blade is None:
                self._park("blade")
            elif self.blade_shape == "point":
                self._place("blade", state.blade[0], math.pi / 2, axis="x")
            else:
                self._place_segment("blade", state.blade)

    def contacts(self) -> list[RawContact]:
        """Every (limb link, object) pair in contact now, by ``getClosestPoints`` at 0 m."""
        found = []
        for name, body in self.bodies.items():
            for link in (UPPER_ARM, FOREARM, FOIL, TIP):
                points = pybullet.getClosestPoints(self.robot, body, 0.0, linkIndexA=link,
                                                   physicsClientId=self.client)
                if not points:
                    continue
                deepest = min(points, key=lambda p: p[8])  # p[8]: distance, < 0 inside
                on_limb, on_object = deepest[5], deepest[6]
                found.append(RawContact(
                    link, name, (float(on_object[0]) - self.x0, float(on_object[2]) - self.z0),
                    (float(on_limb[0]) - self.x0, float(on_limb[2]) - self.z0)))
        return found

    # -- camera ----------------------------------------------------------------------------

    def render(self, width: int, height: int) -> np.ndarray:
        """An RGB image ``(height, width, 3)`` uint8 of the scene, seen from the side."""
        c = self.client
        view = pybullet.computeViewMatrix(
            cameraEyePosition=[CAMERA_TARGET_X_M, -CAMERA_DISTANCE_M, self.z0 - 0.1],
            cameraTargetPosition=[CAMERA_TARGET_X_M, 0.0, self.z0 - 0.1],
            cameraUpVector=[0, 0, 1], physicsClientId=c)
        proj = pybullet.computeProjectionMatrixFOV(
            fov=40.0, aspect=width / height, nearVal=0.05, farVal=10.0, physicsClientId=c)
        _, _, rgba, _, _ = pybullet.getCameraImage(
            width, height, viewMatrix=view, projectionMatrix=proj,
            renderer=pybullet.ER_TINY_RENDERER, physicsClientId=c)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    # -- internals -------------------------------------------------------------------------

    def _capsule(self, length: float, rgba: list[float]) -> tuple[int, int]:
        c = self.client
        col = pybullet.createCollisionShape(pybullet.GEOM_CAPSULE, radius=BLADE_RADIUS_M,
                                            height=length, physicsClientId=c)
        vis = pybullet.createVisualShape(pybullet.GEOM_CAPSULE, radius=BLADE_RADIUS_M,
                                         length=length, rgbaColor=rgba, physicsClientId=c)
        return col, vis

    def _ghost(self, collision: int, visual: int) -> int:
        c = self.client
        body = pybullet.createMultiBody(0, collision, visual, basePosition=PARKED,
                                        physicsClientId=c)
        # no collision response with the limb: contacts are queried, not simulated
        for link in range(-1, pybullet.getNumJoints(self.robot, physicsClientId=c)):
            pybullet.setCollisionFilterPair(self.robot, body, link, -1, 0, physicsClientId=c)
        return body

    def _place(self, name: str, point: np.ndarray, angle: float, axis: str = "y") -> None:
        euler = [angle, 0.0, 0.0] if axis == "x" else [0.0, angle, 0.0]
        pybullet.resetBasePositionAndOrientation(
            self.bodies[name], [float(point[0]), 0.0, float(point[1]) + self.z0],
            pybullet.getQuaternionFromEuler(euler), physicsClientId=self.client)

    def _place_segment(self, name: str, pts: np.ndarray) -> None:
        d = pts[1] - pts[0]
        # the capsule's axis is its local z; a rotation β about y takes z to (sin β, 0, cos β)
        self._place(name, (pts[0] + pts[1]) / 2, math.atan2(d[0], d[1]))

    def _park(self, name: str) -> None:
        pybullet.resetBasePositionAndOrientation(self.bodies[name], PARKED, [0, 0, 0, 1],
                                                 physicsClientId=self.client)


SceneHost = BulletScene


@dataclass
class Puppet:
    """The opponent's blade as a person moves it (issue 16 part 7, ``PUT /v1/scene/puppet``).

    The person posts target poses; at every control tick (:meth:`step`) the blade moves
    towards the latest one as a rigid body — its centre along the straight line, its angle
    the short way round — scaled so that no point of it moves faster than
    :data:`protocol.messages.PUPPET_SPEED_M_S` (a point's displacement is at most
    |Δc| + |Δθ|·L/2 for a blade of length L). Entering P (from out of it) is a jump to the
    posted pose: the blade comes into the plane from across it. A parry (the foil on the
    blade) beats the blade out of P for the rest of the pass: poses are ignored until a null
    one ends the pass (the brain's prior after a parry, ``AfterParry()``: the blade leaves P
    at once)."""

    length_m: float
    """The scene's blade: a segment this long (0: a point blade)."""
    target: np.ndarray | None = None
    pose: np.ndarray | None = None
    parried: bool = False
    accepted: int = 0
    last_t_s: float | None = None
    # the jitter buffer: (control time to play, pose or None) in order; the sender's clock
    # offset (least arrival − stamp), the last stamp and the last play time
    queue: deque[tuple[float, np.ndarray | None]] = field(default_factory=deque)
    played: tuple[float, np.ndarray | None] | None = None  # the last pose whose time came
    late: int = 0  # stamped poses that arrived after their time to play
    offset_s: float = math.inf
    last_stamp_s: float | None = None
    last_play_s: float = -math.inf

    @staticmethod
    def of(scenario: Scenario) -> Puppet:
        blade = scenario.objects.blade
        if blade is None:
            raise PuppetPoseRefused("objects.blade", "a puppet scene needs a blade to move")
        pts = np.asarray(blade.points_m, dtype=float)
        return Puppet(length_m=0.0 if len(pts) == 1 else float(np.hypot(*(pts[1] - pts[0]))))

    def set(self, blade_m: list[tuple[float, float]] | None, stamp_s: float | None = None,
            now_s: float = 0.0) -> None:
        """Hold a posted pose (None: out of P), made at ``stamp_s`` on the sender's clock
        (None: play it on arrival), arriving at control time ``now_s``.

        Raises:
            PuppetPoseRefused: a point out of reach, the wrong number of points, a segment
                whose length is not the scene's blade's, or a stamp that does not increase.
        """
        pose = None if blade_m is None else self._checked(blade_m)
        if stamp_s is None:
            play = now_s
        else:
            if self.last_stamp_s is not None and not stamp_s > self.last_stamp_s:
                raise PuppetPoseRefused("t_s", f"{stamp_s} s must be later than the previous "
                                        f"pose's {self.last_stamp_s} s")
            self.last_stamp_s = stamp_s
            self.offset_s = min(self.offset_s, now_s - stamp_s)
            play = stamp_s + self.offset_s + PUPPET_DELAY_S
            if play < now_s:
                self.late += 1  # it came too late for the buffer: played on arrival
        # in order, and never later than one buffer from now (a sender's clock that jumped)
        play = min(max(play, self.last_play_s), now_s + PUPPET_DELAY_S)
        self.last_play_s = play
        self.queue.append((play, pose))
        self.accepted += 1

    def _checked(self, blade_m: list[tuple[float, float]]) -> np.ndarray:
        pts = np.asarray(blade_m, dtype=float)
        want = 1 if self.length_m == 0.0 else 2
        if len(pts) != want:
            raise PuppetPoseRefused("blade_m", f"the scene's blade is a "
                                    f"{'point' if want == 1 else 'segment'}: give {want} "
                                    f"point(s), got {len(pts)}")
        if np.abs(pts).max() > PUPPET_REACH_M:
            raise PuppetPoseRefused("blade_m", f"points must lie within {PUPPET_REACH_M:g} m "
                                    f"of the shoulder along each axis, got {pts.tolist()}")
        if want == 2:
            length = float(np.hypot(*(pts[1] - pts[0])))
            if abs(length - self.length_m) > PUPPET_LENGTH_TOLERANCE_M:
                raise PuppetPoseRefused("blade_m", f"the blade is rigid: its length is "
                                        f"{self.length_m:.4f} m, got {length:.4f} m")
        return pts

    def step(self, control_t_s: float) -> np.ndarray | None:
        """The blade's pose at this control tick (None: out of P), moved towards the target
        at most :data:`PUPPET_SPEED_M_S` since the last tick."""
        dt = 0.0 if self.last_t_s is None else max(control_t_s - self.last_t_s, 0.0)
        self.last_t_s = control_t_s
        while self.queue and self.queue[0][0] <= control_t_s + 1e-9:
            self.played = self.queue.popleft()
            self.target = self.played[1]
            if self.target is None:
                self.parried = False  # the pass is over; the next may be parried again
        if self.target is not None and self.queue and self.queue[0][1] is not None \
                and self.played is not None:
            # between two poses of a pass, the blade goes from one to the next at a steady
            # pace (a first-order hold: a drag sampled at the pointer's rate is played as the
            # motion it samples, not as steps)
            (t0, last), (t1, nxt) = self.played, self.queue[0]
            if t1 > t0 and last is not None and nxt is not None:
                self.target = _rigid_lerp(last, nxt, (control_t_s - t0) / (t1 - t0))
        if self.target is None or self.parried:
            self.pose = None
        elif self.pose is None:
            self.pose = self.target.copy()  # enters P where it is posted
        else:
            self.pose = _rigid_step(self.pose, self.target, PUPPET_SPEED_M_S * dt)
        return None if self.pose is None else self.pose.copy()

    def status(self) -> PuppetStatus:
        return PuppetStatus(accepted=self.accepted, in_plane=self.pose is not None,
                            parried=self.parried, late=self.late)


def _rigid_lerp(a: np.ndarray, b: np.ndarray, f: float) -> np.ndarray:
    """The rigid pose a fraction ``f`` (0–1) of the way from ``a`` to ``b`` (``(n, 2)``):
    centre along the line, angle the short way round."""
    f = min(max(f, 0.0), 1.0)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    c = ca + f * (cb - ca)
    if len(a) == 1:
        return c[None, :]
    a0 = math.atan2(*(a[1] - a[0])[::-1])
    a1 = math.atan2(*(b[1] - b[0])[::-1])
    ang = a0 + f * ((a1 - a0 + math.pi) % (2 * math.pi) - math.pi)
    u = float(np.hypot(*(a[1] - a[0]))) / 2 * np.array([math.cos(ang), math.sin(ang)])
    return np.array([c - u, c + u])


def _rigid_step(pose: np.ndarray, target: np.ndarray, max_move_m: float) -> np.ndarray:
    """``pose`` moved rigidly towards ``target`` (both ``(n, 2)``, n = 1 or 2) so that no
    point moves more than ``max_move_m``: centre and angle interpolated together."""
    c0, c1 = pose.mean(axis=0), target.mean(axis=0)
    dc = c1 - c0
    if len(pose) == 1:
        dth, half = 0.0, 0.0
    else:
        a0 = math.atan2(*(pose[1] - pose[0])[::-1])
        a1 = math.atan2(*(target[1] - target[0])[::-1])
        dth = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
        half = float(np.hypot(*(pose[1] - pose[0]))) / 2
    move = float(np.hypot(*dc)) + abs(dth) * half
    if move <= max_move_m:
        return target.copy()
    f = max_move_m / move
    c = c0 + f * dc
    if len(pose) == 1:
        return c[None, :]
    a = a0 + f * dth
    u = half * np.array([math.cos(a), math.sin(a)])
    return np.array([c - u, c + u])


@dataclass
class _Episode:
    last_seen_s: float  # control clock


@dataclass
class SceneRunner:
    """The scene clock, the parry and the contact episodes; see the module docstring.

    The clock runs on the control clock: scene time = control time − ``t0_control_s``, frozen
    at the scenario's horizon. It starts with a trajectory (``start_with_scene``) or on its
    own (``POST /v1/scene/start``)."""

    scenario: Scenario | None = None
    t0_control_s: float | None = None
    parry_times_s: list[float] = field(default_factory=list)
    started_by: str | None = None
    episodes: dict[tuple[str, str, str], _Episode] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)
    _last_state: SceneState | None = None
    # the script is withheld from clients (PUT /v1/scene?observe_only=true): they see only
    # the sensor's present state (issue 16)
    observe_only: bool = False
    # a person moves the blade (PUT /v1/scene?puppet=true): its poses, not the script's
    puppet: Puppet | None = None

    def loaded(self) -> bool:
        return self.scenario is not None

    def running(self, control_t_s: float) -> bool:
        """Whether the clock runs (started, and short of the horizon)."""
        with self.lock:
            if self.scenario is None or self.t0_control_s is None:
                return False
            return control_t_s - self.t0_control_s < self.scenario.horizon_s

    def use(self, scenario: Scenario | None, observe_only: bool = False,
            puppet: bool = False) -> None:
        """Play ``scenario`` (None: no scene); with ``observe_only`` its script is withheld
        from clients, set under the same lock so that no answer shows it unwithheld. With
        ``puppet`` the blade is a person's (:class:`Puppet`): withheld too (its poses reach
        clients only as the sensor sees the blade), the script's blade unused."""
        made = Puppet.of(scenario) if puppet and scenario is not None else None
        with self.lock:
            self.scenario = scenario
            self.observe_only = observe_only or made is not None
            self.puppet = made
            self.t0_control_s = None
            self.parry_times_s = []
            self.started_by = None
            self.episodes.clear()
            self._last_state = None if scenario is None else self._scene_at(0.0)

    def start_clock(self, control_t_s: float, by: str | None) -> None:
        with self.lock:
            self.t0_control_s = control_t_s
            self.parry_times_s = []
            self.started_by = by
            # contact episodes go on across a (re)start: one that is under way is not new

    def clock(self, control_t_s: float) -> float | None:
        """Scene time at a control time; None without a scene, 0 before the clock starts."""
        with self.lock:
            return self._clock(control_t_s)

    def _clock(self, control_t_s: float) -> float | None:
        if self.scenario is None:
            return None
        if self.t0_control_s is None:
            return 0.0
        return min(max(control_t_s - self.t0_control_s, 0.0), self.scenario.horizon_s)

    def state_at(self, control_t_s: float) -> SceneState | None:
        with self.lock:
            t = self._clock(control_t_s)
            if self.scenario is None or t is None:
                return None
            state = self._scene_at(t)
            if self.puppet is not None:
                blade = self.puppet.step(control_t_s)
                state = SceneState(state.t, state.body, blade, state.obstacles)
            self._last_state = state
            return state

    def _scene_at(self, t: float) -> SceneState:
        """The script's scene at t (lock held); a puppet's blade as it stands now."""
        assert self.scenario is not None
        state = scene_at(self.scenario, t, self.parry_times_s)
        if self.puppet is not None:
            pose = self.puppet.pose
            state = SceneState(state.t, state.body, None if pose is None else pose.copy(),
                               state.obstacles)
        return state

    def pose_puppet(self, blade_m: list[tuple[float, float]] | None, stamp_s: float | None,
                    control_t_s: float) -> PuppetStatus:
        """A person's pose of the blade (``PUT /v1/scene/puppet``).

        Raises:
            NotAPuppet: the scene is not a puppet scene (or there is none).
            PuppetPoseRefused: the pose is refused (:meth:`Puppet.set`).
        """
        with self.lock:
            if self.puppet is None:
                raise NotAPuppet(self.scenario is not None)
            self.puppet.set(blade_m, stamp_s, control_t_s)
            return self.puppet.status()

    def status(self, control_t_s: float) -> SceneStatus:
        with self.lock:
            if self.scenario is None:
                return SceneStatus(loaded=False)
            t = self._clock(control_t_s) or 0.0
            state = self._scene_at(t)
            if self.observe_only:
                # what a sensor would report, noise included; the name is withheld too (a
                # client could look the shipped script up by it)
                state = self.scenario.observation.perturb(state)
            return SceneStatus(
                loaded=True, name=None if self.observe_only else self.scenario.name,
                running=self.t0_control_s is not None,
                t_s=t, horizon_s=self.scenario.horizon_s,
                parry_time_s=self.parry_times_s[0] if self.parry_times_s else None,
                parry_times_s=list(self.parry_times_s),
                body_m=state.body,
                blade_m=None if state.blade is None else [(float(p[0]), float(p[1]))
                                                          for p in state.blade],
                puppet=self.puppet is not None)

    def observation(self) -> OpponentObservation | None:
        """The opponent as the scene last posed it (the tick's scene time), through the
        scenario's sensor noise; None without a scene."""
        with self.lock:
            if self.scenario is None or self._last_state is None:
                return None
            return observation_of(self.scenario.observation.perturb(self._last_state),
                                  "simulation")

    def classify(self, contacts: list[RawContact], control_t_s: float,
                 tip_m: tuple[float, float], hand_m: tuple[float, float]
                 ) -> list[ContactEvent]:
        """The events that begin at this tick (seq 0: the controller numbers them)."""
        with self.lock:
            if self.scenario is None:
                return []
            t = self._clock(control_t_s)
            assert t is not None
            current: dict[tuple[str, str, str], RawContact] = {}
            tip_on = {c.obj for c in contacts if c.link == TIP}
            for c in contacts:
                kind = self._kind(c, tip_on)
                if kind is None:
                    continue
                key: tuple[str, str, str] = (kind, LINK_NAMES[c.link], c.obj)
                # the tip zone's contact stands for the foil's, and it is the one reported
                if key not in current or c.link == TIP:
                    current[key] = c
            events = []
            for key, c in current.items():
                episode = self.episodes.get(key)
                if episode is None or control_t_s - episode.last_seen_s > EPISODE_GAP_S:
                    events.append(self._event(KINDS[key[0]], c, t, control_t_s, tip_m, hand_m))
                self.episodes[key] = _Episode(last_seen_s=control_t_s)
                if key[0] == "defence" and self._new_parry(t):
                    # a parry: from now on the opponent follows after_parry
                    self.parry_times_s.append(t)
                if key[0] == "defence" and self.puppet is not None:
                    # the person's blade is beaten out of P for the rest of its pass
                    self.puppet.parried = True
            return events

    def _new_parry(self, t: float) -> bool:
        """Whether a defence contact at scene time t parries a new pass of the blade (the
        first, or a renewed attack once the parried blade has left)."""
        assert self.scenario is not None
        if not self.parry_times_s:
            return True
        return t > self.parry_times_s[-1] + self.scenario.after_parry.blade_exit_s

    def _kind(self, c: RawContact, tip_on: set[str]) -> ContactKind | None:
        foil = c.link in (FOIL, TIP)
        if c.obj == "blade":
            return "defence" if foil else "hit"
        if c.obj == "body":
            if c.link == TIP:
                return "attack"
            if c.link == FOIL and "body" in tip_on:
                return None  # the same touch as the tip's
            return "block"
        return "block"

    def _event(self, kind: ContactKind, c: RawContact, t: float, control_t_s: float,
               tip_m: tuple[float, float], hand_m: tuple[float, float]) -> ContactEvent:
        assert self.scenario is not None
        body = self.scenario.objects.body
        fraction = lethality = None
        state = self._last_state
        if c.obj == "body" and body is not None and state is not None and state.body:
            feet, top = state.body[2], state.body[3]
            fraction = float(np.clip((c.point_m[1] - feet) / (top - feet), 0.0, 1.0))
            if kind == "attack":
                lethality = float(body.lethality_at(fraction))
        foil_fraction = None
        if c.link in (FOIL, TIP):
            hand, tip = np.asarray(hand_m), np.asarray(tip_m)
            d = tip - hand
            s = float(np.dot(np.asarray(c.on_limb_m) - hand, d) / float(np.dot(d, d)))
            foil_fraction = min(max(s, 0.0), 1.0)
        return ContactEvent(seq=0, kind=kind, t_s=t, control_time_s=control_t_s,
                            link=LINK_NAMES[c.link],  # type: ignore[arg-type]
                            object=c.obj, point_m=c.point_m, height_m=c.point_m[1],
                            height_fraction=fraction, lethality=lethality,
                            foil_fraction=foil_fraction)


# ---------------------------------------------------------------------------- the observed opponent


def observation_of(state: SceneState, source: str) -> OpponentObservation:
    """A :class:`SceneState` as the wire's :class:`OpponentObservation` (body and blade)."""
    blade = None if state.blade is None else [(float(p[0]), float(p[1])) for p in state.blade]
    body = None if state.body is None else tuple(float(v) for v in state.body)
    return OpponentObservation(t_s=max(state.t, 0.0), body_m=body,  # type: ignore[arg-type]
                               blade_m=blade, source=source)  # type: ignore[arg-type]


@dataclass
class OpponentFeed:
    """The opponent the telemetry reports (issue 16): the simulated scene's sensor when a scene
    is loaded, otherwise what an external tracker last posted (``POST /v1/opponent``, robot
    mode). Thread-safe: the tracker's route writes, the telemetry reads."""

    latest: OpponentObservation | None = None
    accepted: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def post(self, obs: OpponentObservation, scene: SceneRunner | None) -> tuple[int, float]:
        """Hold a tracker's observation; ``(accepted, t_s)``.

        Raises:
            SceneIsTheOpponent: a simulated scene is loaded (it is the opponent then).
            ObservationOutOfOrder: ``t_s`` does not increase.
        """
        if scene is not None and scene.loaded():
            raise SceneIsTheOpponent()
        with self.lock:
            if self.latest is not None and not obs.t_s > self.latest.t_s:
                raise ObservationOutOfOrder(obs.t_s, self.latest.t_s)
            self.latest = obs.model_copy(update={"source": "tracker"})
            self.accepted += 1
            return self.accepted, obs.t_s

    def reset(self) -> None:
        with self.lock:
            self.latest = None
            self.accepted = 0

    def current(self, scene: SceneRunner | None) -> OpponentObservation | None:
        """What the telemetry carries now: the simulated scene's sensor, else the tracker's."""
        if scene is not None:
            seen = scene.observation()
            if seen is not None:
                return seen
        with self.lock:
            return self.latest
