"""The session's person: as set or tracked, its estimate, its motion, and when it goes stale.

The person is kept as a pose (``human``: the dict ``PUT /api/human`` takes, :mod:`app.person_pose`)
moved by ``person_offset`` while a motion plays (a scenario's, or the walk); the bodies a tracker
sends feed :attr:`estimate`, which is what the controller sees (docs/api.md, "The person's estimate").
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from app import person_pose
from solver.errors import ScenarioError
from solver.estimate import Estimate
from solver.geometry import Obstacle
from solver.person import Body, Motion
from solver.scenario import validate_body, validate_gaze_pose, validate_motion, validate_radii
from solver.terms import Human

# [m] the tracker's noise per coordinate the person's estimate assumes: assuming more noise than
# the tracker has costs little (1 cm of noise told 3 cm: a standing person reads 0.026 m/s at the
# 95th percentile, a walk 0.95–1.24 m/s 0.3 s after it starts), assuming less is ruinous (2 cm
# told 1 cm: 3 m/s for a person standing still), so the default is a poor tracker's 3 cm.
TRACKER_NOISE = 0.03
PREDICT_HOLD = 0.5  # [s] the estimate is predicted at most this far past its newest data, then held there
CLOCK_SKEW = 10.0  # [s] a tracker's `t` this close to the app's Unix time is taken as Unix time
DEFAULT_HUMAN = {"eye": [1.2, -0.9, 0.6], "gaze": [-1.0, 0.6, -0.6]}


def _shifted(pose: dict, offset: np.ndarray) -> dict:
    """The pose translated by ``offset`` [m] (eyes and joints)."""
    out = {**pose, "eye": np.add(pose["eye"], offset).tolist()}
    if "body" in pose:
        out["body"] = {name: np.add(p, offset).tolist() for name, p in pose["body"].items()}
    return out


class HumanMixin:
    """The person's part of :class:`app.session.Session`."""

    def _load_human(self, human: dict) -> None:
        """The person of a scenario's ``human`` section, else :data:`DEFAULT_HUMAN`, placed (no tracker data)."""
        # the person as last set (a motion's start while one plays); the motion moves it by person_offset
        self.human = {
            "eye": list(human.get("eye", DEFAULT_HUMAN["eye"])),
            "gaze": list(human.get("gaze", DEFAULT_HUMAN["gaze"])),
            **{key: dict(human[key]) for key in ("body", "radii") if key in human},
        }
        self.human_updated = time.monotonic()
        self.human_timeout: float | None = None
        self.human_stale = False
        self.replay: dict | None = None  # a built-in clip playing (play_clip)
        self._restart_estimate()
        # a scenario's motion plays on the session's clock from each leg's start, looping with the trajectory
        self.motion = Motion(tuple(human["motion"])) if "motion" in human else None
        self.motion_loops = True
        self.person_offset = np.zeros(3)

    def human_pose(self) -> dict:
        """The person as it is now: ``eye``, ``gaze``, ``body`` and ``radii`` when given, and
        ``timeout`` [s] when the tracker gave one (docs/api.md)."""
        with self.lock:
            pose = self._pose_now()
            if self.human_timeout is not None:
                pose["timeout"] = self.human_timeout
            return pose

    def human_data(self) -> dict:
        """``GET /api/human``: :meth:`human_pose` (the data as last given) and, while tracker data
        feeds it, ``estimate``: what the controller sees (:meth:`solver.estimate.Estimate.as_dict`,
        ``uncertainty`` [m]), with ``rejected`` (reason → joint measurements refused since the
        estimate restarted) and ``refused`` (joint → reason, of the last update that refused any)."""
        with self.lock:
            pose = self.human_pose()
            estimate = self._estimate_now(time.monotonic())
            if estimate is not None:
                pose["estimate"] = {
                    **estimate.as_dict(),
                    "uncertainty": estimate.uncertainty,
                    "rejected": dict(self.estimate.rejected),
                    "refused": dict(self.refused),
                }
            return pose

    def set_human(
        self, eye, gaze, timeout: float | None = None, body=None, radii=None, t=None, tracked: bool = True
    ) -> dict:
        """Puts the person's eyes [m], gaze direction (non-zero) and body; a motion or clip playing stops.

        A body from a tracker (``tracked``) feeds the person's estimate (:class:`solver.estimate.PersonEstimate`),
        which is what the controller sees: positions and velocities filtered, outliers refused. A
        person placed (not ``tracked``: the 3D page's drag) or given without a body restarts the
        estimate: the controller sees the pose as given, still.

        Args:
            eye, gaze: G1 [m] and G2 − G1.
            timeout: how long this data holds [s]. Older than that, the person is *stale*: the
                gaze term is off and the whole last known body is an obstacle (a keep-out
                volume), until fresh data comes. None (the GUI's person): it never goes stale.
            body: joint name → position [m] (:func:`solver.scenario.validate_body`), or None:
                the person is the head sphere at the eyes.
            radii: radius overrides [m] of the body's parts (:func:`solver.scenario.validate_radii`).
            t: when the data describes the person, on the tracker's clock [s] (:meth:`_data_time`);
                None: when it is received.
            tracked: tracker data (True) or a person placed (False).

        Raises:
            ScenarioError: naming the field (``human.body.wrist_left[2]``); nothing changed.
        """
        eye, gaze = validate_gaze_pose(eye, gaze)
        pose = {"eye": eye, "gaze": gaze}
        if body is not None:
            pose["body"] = validate_body(body)
        if radii is not None:
            pose["radii"] = validate_radii(radii)
        number = isinstance(timeout, (int, float)) and not isinstance(timeout, bool)
        if timeout is not None and not (number and 0 < timeout < float("inf")):
            raise ScenarioError("human.timeout", f"expected a positive number of seconds, got {timeout!r}")
        stamped = isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
        if t is not None and not stamped:
            raise ScenarioError("human.t", f"expected a finite time [s] on the tracker's clock, got {t!r}")
        with self.lock:
            now = time.monotonic()
            if tracked and "body" in pose:
                reasons = self.estimate.update(self._data_time(t, now), pose["body"])
                self.tracked = True
                if reasons:
                    self.refused = reasons
                    self.tracker_rejected += sum(reason != "reacquired" for reason in reasons.values())
            else:
                self._restart_estimate()
            self.human, self.motion, self.person_offset, self.replay = pose, None, np.zeros(3), None
            self.human_updated = now
            self.human_timeout = None if timeout is None else float(timeout)
            self.human_stale = False  # fresh data: the next period has the gaze term back
            self.version += 1
            self._edited()
            return self.human_pose()

    def _restart_estimate(self) -> None:
        """Forgets the tracker's data: the controller sees the person as set, until new data comes."""
        self.estimate.reset()
        self.tracked = False  # the estimate has data since it restarted
        self.refused: dict[str, str] = {}
        self.clock_offset: float | None = None  # monotonic − the tracker's clock [s], as learnt

    def _data_time(self, t: float | None, now: float) -> float:
        """The tracker's time ``t`` [s] on the session's monotonic clock (``now`` without one).

        A ``t`` within :data:`CLOCK_SKEW` of the app's Unix time is Unix time (a tracker on this
        host or an NTP-synchronised one): its latency is known and the estimate predicts over it.
        Another clock's offset is learnt as the smallest ``now − t`` seen (the fastest delivery):
        a steady latency then reads as none, only its variations show. Data from the future is
        taken as of ``now``; a clock that jumps back by more than :data:`CLOCK_SKEW` is learnt anew.
        """
        if t is None:
            return now
        unix = now - time.time()
        if abs(t + unix - now) < CLOCK_SKEW:
            return min(t + unix, now)
        gap = now - t
        if self.clock_offset is None or gap < self.clock_offset or gap > self.clock_offset + CLOCK_SKEW:
            self.clock_offset = gap
        return min(t + self.clock_offset, now)

    def _estimate_now(self, now: float) -> Estimate | None:
        """The estimate at ``now`` [s, monotonic], predicted at most :data:`PREDICT_HOLD` past its
        newest data (then held); None without tracker data since it restarted, or while a motion plays."""
        if not self.tracked or self.motion is not None:
            return None
        estimate = self.estimate.predict(now)
        if estimate is not None and estimate.age > PREDICT_HOLD:
            estimate = self.estimate.predict(now - (estimate.age - PREDICT_HOLD))
        return estimate

    def _controlled_human(self, now: float) -> Human:
        """The person the controller sees at ``now``: the estimate while tracker data feeds it
        (its joints, their velocities and its uncertainty; the eyes carried with its head), else
        the person as set, moving with the motion playing."""
        estimate = self._estimate_now(now)
        if estimate is None:
            return self._human(self._human_velocity(now))
        pose = self._pose_now()
        head = pose.get("body", {}).get("head")
        return estimate.human(np.array(pose["eye"]), np.array(pose["gaze"]), pose.get("radii"), head)

    def set_body(self, on: bool) -> None:
        """Gives the person a standing body around its eyes (:func:`app.person_pose.standing_body`), or
        takes its body away (the person is then the head sphere); a motion playing goes on."""
        with self.lock:
            if on == ("body" in self.human):
                return
            if on:
                self.human["body"] = person_pose.standing_body(self.human)
            else:
                del self.human["body"]
            self._restart_estimate()  # a person placed, not tracked
            self.version += 1
            self._edited()

    def walk_toward_robot(self) -> None:
        """Plays :func:`app.person_pose.walk` toward the hand, once, from the person's pose now.

        Raises:
            ScenarioError: the person is too close to the hand to walk up to it.
        """
        with self.lock:
            pose = self._pose_now()
            motion = Motion(tuple(validate_motion(person_pose.walk(pose, self.metrics["p_ee"]))))
            self.human, self.person_offset = pose, np.zeros(3)
            self.motion, self.motion_loops, self.motion_start = motion, False, self.sim_time
            self.human_updated, self.human_timeout, self.human_stale = time.monotonic(), None, False
            self.replay = None
            self._restart_estimate()
            self.version += 1
            self._edited()

    def human_status(self) -> dict[str, Any]:
        """``stale``, ``age_s`` (since the last update [s]), ``timeout`` [s] or None, ``velocity``
        [m/s] or None (not measured: the estimate's while tracker data feeds it), ``walking`` (a
        motion plays), ``clip`` (the built-in clip playing, or None), and while stale ``obstacles``."""
        with self.lock:
            now = time.monotonic()
            velocity = self._human_velocity(now)
            status = {
                "stale": self._human_is_stale(now),
                "age_s": now - self.human_updated,
                "timeout": self.human_timeout,
                "velocity": None if velocity is None else velocity.tolist(),
                "walking": self.motion is not None,
                "clip": None if self.replay is None else self.replay["name"],
            }
            if status["stale"]:
                status["obstacles"] = [
                    {"id": o.id, "shape": "capsule", "a": o.a.tolist(), "b": o.b.tolist(), "radius": o.radius}
                    for o in self._stale_obstacles()
                ]
            return status

    def _advance_motion(self) -> None:
        """Moves the person to where the motion has it at the session's time; a motion played
        once ends after its last entry, leaving the person there."""
        if self.motion is None:
            return
        elapsed = self.sim_time - self.motion_start
        self.person_offset = self.motion.offset(elapsed)
        if not self.motion_loops and elapsed >= max(e["to"] for e in self.motion.entries):
            self.human, self.motion, self.person_offset = self._pose_now(), None, np.zeros(3)
            self.version += 1

    def _pose_now(self) -> dict:
        """The person as set, moved by the motion (a copy)."""
        return _shifted(self.human, self.person_offset)

    def _human_velocity(self, now: float) -> np.ndarray | None:
        """The motion's velocity while one plays; else the estimate's (the mean of its joints')
        while tracker data feeds it; else None (not measured)."""
        if self.motion is not None:
            return self.motion.velocity(self.sim_time - self.motion_start)
        estimate = self._estimate_now(now)
        return None if estimate is None else estimate.velocity

    def _body(self, pose: dict) -> Body | None:
        if "body" not in pose and "radii" not in pose:
            return None
        return Body.from_dict(pose.get("body", {}), pose.get("radii"))

    def _human(self, velocity: np.ndarray | None = None) -> Human:
        """The person now, with its body, moving at ``velocity`` [m/s] (None: not measured)."""
        pose = self._pose_now()
        return Human(np.array(pose["eye"]), np.array(pose["gaze"]), self._body(pose), velocity)

    def _refresh_human(self, now: float) -> bool:
        """Updates whether the person is stale; True if so."""
        stale = self._human_is_stale(now)
        if stale != self.human_stale:
            self.human_stale = stale
            self.version += 1  # the viewer draws the stale person as a keep-out volume, or stops
        return stale

    def _human_is_stale(self, now: float) -> bool:
        return self.human_timeout is not None and now - self.human_updated > self.human_timeout

    def _stale_obstacles(self) -> list[Obstacle]:
        """The whole last known person (its body and head sphere) as still obstacles."""
        return self._human().figure().obstacles(0.0)
