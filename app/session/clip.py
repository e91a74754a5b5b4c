"""A built-in clip played in the Person folder: its frames feed the person's estimate as a tracker's would."""

from __future__ import annotations

import math
import time

import numpy as np

from app import person_pose
from solver.errors import ScenarioError
from solver.recording import Recording, load_clip
from solver.scenario import validate_body

REPLAY_RATE = 30.0  # [Hz] a built-in clip played in the Person folder feeds the estimate this often


class ClipMixin:
    """The clip's part of :class:`app.session.Session`: :attr:`replay` while one plays."""

    def play_clip(self, name: str) -> None:
        """Plays the built-in recording ``name`` (:data:`solver.recording.CLIPS`) once from where
        the person stands, facing where they face: at :data:`REPLAY_RATE` its frames feed the
        estimate as a tracker's would (no noise, no latency); at its end the person stands at
        its last frame, placed.

        Raises:
            ScenarioError: (``human.recording.file``) an unknown clip, or one that would take the
                person out of the workspace from here; nothing changed.
        """
        track = load_clip(name)
        with self.lock:
            pose = self._pose_now()
            body = pose.get("body") or person_pose.standing_body(pose)
            ahead = person_pose.facing(pose)
            recording = Recording(
                track, offset=person_pose.root({**pose, "body": body}), yaw=math.atan2(ahead[1], ahead[0])
            )
            for end in (0.0, recording.duration):
                try:
                    validate_body({k: v.tolist() for k, v in recording.joints(end).items()})
                except ScenarioError as error:
                    raise ScenarioError("human.recording.file", f"{name} would take the person {error}") from None
            # the eyes keep their place on the head: where the clip's head starts, as on the person's
            first = recording.joints(0.0)
            eye0 = first["head"] + np.subtract(pose["eye"], body["head"]) if "head" in body else np.array(pose["eye"])
            self.motion, self.person_offset = None, np.zeros(3)
            self._restart_estimate()
            self.replay = {
                "recording": recording,
                "start": time.monotonic(),
                "eye": eye0,
                "gaze": np.array(pose["gaze"], float),
                "radii": pose.get("radii"),
                "fed": -np.inf,
                "name": name,
            }
            self.human_timeout, self.human_stale = None, False
            self._advance_replay(time.monotonic())
            self._edited()

    def stop_clip(self) -> None:
        """Ends the clip playing: the person stands where it has them, placed."""
        with self.lock:
            if self.replay is not None:
                self._advance_replay(time.monotonic(), end=True)
                self._edited()

    def _advance_replay(self, now: float, end: bool = False) -> None:
        """Feeds the clip's frame at ``now`` to the estimate, at most at :data:`REPLAY_RATE`; after
        its end (or with ``end``) the person is placed at the last frame and the clip is over."""
        replay = self.replay
        if replay is None or (now - replay["fed"] < 1.0 / REPLAY_RATE and not end):
            return
        recording, elapsed = replay["recording"], now - replay["start"]
        over = end or elapsed >= recording.duration
        elapsed = min(elapsed, recording.duration)
        eye, gaze = recording.gaze_pose(elapsed, replay["eye"], replay["gaze"])
        body = {name: p.tolist() for name, p in recording.joints(elapsed).items()}
        self.human = {"eye": eye.tolist(), "gaze": gaze.tolist(), "body": body}
        if replay["radii"]:
            self.human["radii"] = replay["radii"]
        self.human_updated, replay["fed"] = now, now
        if over:
            self.replay = None
            self._restart_estimate()
        else:
            self.estimate.update(now, body)
            self.tracked = True
        self.version += 1
