"""A finished study's result and its schedules as numpy arrays."""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, Optional

import numpy as np

from . import pb


@dataclasses.dataclass(frozen=True)
class DroneTrack:
    """One follower's setpoints (DroneTrack), one row per setpoint time.

    `t`: (n,) s from the schedule start; `position`: (n, 3) m and `velocity`: (n, 3) m/s, world
    (ENU) frame, columns x, y, z.
    """

    follower: int
    system_id: int
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray


@dataclasses.dataclass(frozen=True)
class ServoTrack:
    """One servo's goals (ServoTrack), one entry per command time.

    `t`: (n,) s; `goal_rad`: (n,) rad (joint frame); `goal_ticks`: (n,) int64 register values;
    `predicted_torque_nm`: (n,) N·m static torque at each command (empty when not predicted).
    """

    id: int
    joint: str
    model: str
    t: np.ndarray
    goal_rad: np.ndarray
    goal_ticks: np.ndarray
    predicted_torque_nm: np.ndarray
    profile_velocity_rad_s: float
    min_rad: float
    max_rad: float
    max_speed_rad_s: float
    stall_torque_nm: float


def drone_tracks(schedule: "pb.swarmgear.DroneSchedule") -> Dict[int, DroneTrack]:
    """A DroneSchedule's tracks as arrays, keyed by follower index (1-based)."""
    tracks = {}
    for tr in schedule.tracks:
        tracks[tr.follower] = DroneTrack(
            follower=tr.follower,
            system_id=tr.system_id,
            t=np.asarray(tr.times_s, dtype=np.float64),
            position=_xyz(tr.position),
            velocity=_xyz(tr.velocity),
        )
    return tracks


def servo_tracks(schedule: "pb.swarmgear.ServoSchedule") -> Dict[str, ServoTrack]:
    """A ServoSchedule's tracks as arrays, keyed by joint name (e.g. "leg0.shoulder")."""
    tracks = {}
    for tr in schedule.tracks:
        tracks[tr.joint] = ServoTrack(
            id=tr.id,
            joint=tr.joint,
            model=tr.model,
            t=np.asarray(tr.times_s, dtype=np.float64),
            goal_rad=np.asarray(tr.goal_rad, dtype=np.float64),
            goal_ticks=np.asarray(tr.goal_ticks, dtype=np.int64),
            predicted_torque_nm=np.asarray(tr.predicted_torque_nm, dtype=np.float64),
            profile_velocity_rad_s=tr.profile_velocity_rad_s,
            min_rad=tr.min_rad,
            max_rad=tr.max_rad,
            max_speed_rad_s=tr.max_speed_rad_s,
            stall_torque_nm=tr.stall_torque_nm,
        )
    return tracks


def _xyz(points) -> np.ndarray:
    return np.array([(p.x, p.y, p.z) for p in points], dtype=np.float64).reshape(-1, 3)


class Result:
    """A study's result: `response` is the decoded message the matching unary RPC answers
    (TuneFormationResponse, TuneGaitResponse, TuneMissionResponse or CalibrateDronesResponse).

    `kind` is "formation", "gait", "mission" or "calibration", `study` the study's name
    (`studies/{id}`), `operation` the operation's (`operations/{id}`), `metadata` the last
    OperationMetadata.
    """

    def __init__(self, kind: str, response: Any, operation: str, metadata: "pb.studies.OperationMetadata"):
        self.kind = kind
        self.response = response
        self.operation = operation
        self.metadata = metadata
        self.study: str = metadata.study

    def __repr__(self) -> str:
        return f"Result(kind={self.kind!r}, study={self.study!r}, evaluations={self.metadata.evaluations_done})"

    def drone_schedule(self) -> Dict[int, DroneTrack]:
        """The followers' setpoint schedule (formation, or a mission's formation stage) as
        arrays per follower; `response.schedule.period_s` is its period."""
        schedule = self._drone_schedule()
        if schedule is None:
            raise ValueError(f"a {self.kind} result has no drone schedule")
        return drone_tracks(schedule)

    def servo_schedule(self) -> Dict[str, ServoTrack]:
        """The leader's 12-servo schedule (gait, or a mission's gait stage) as arrays per joint."""
        if self.kind == "gait":
            return servo_tracks(self.response.schedule)
        if self.kind == "mission":
            return servo_tracks(self.response.gait.schedule)
        raise ValueError(f"a {self.kind} result has no servo schedule")

    def _drone_schedule(self) -> Optional["pb.swarmgear.DroneSchedule"]:
        if self.kind == "formation":
            return self.response.schedule
        if self.kind == "mission":
            return self.response.formation.schedule
        return None

    @property
    def params(self):
        """The tuned parameters: ImpedanceParams (formation), GaitParams (gait), the pair
        (GaitParams, ImpedanceParams) for a mission, the pooled DroneModel for a calibration."""
        r = self.response
        if self.kind == "formation":
            return r.params
        if self.kind == "gait":
            return r.params
        if self.kind == "mission":
            return (r.gait.params, r.formation.params)
        return r.pooled.model
