"""A recorded person: joint positions over time that a scenario replays (docs/scenarios.md,
``human.recording``).

A recording is either a built-in motion-capture clip (``mocap:walk``, …) or a CSV file. Both
become a :class:`Track`, the joints' positions at every frame in the recording's own frame (z
up, metres). A :class:`Recording` places a track in the world (``offset``, ``yaw``) and on the
scenario's clock (``start``, ``rate``, ``loop``), and interpolates it linearly between frames:
positions are what the solver needs, so no rotation is interpolated.

The clips are the DeepMimic motion capture (Peng et al., "DeepMimic", SIGGRAPH 2018, MIT
licence) that the ``pybullet`` package ships; they are read where that package is installed.
Each frame of a clip is the pose of DeepMimic's humanoid, whose skeleton is the package's
``humanoid/humanoid.urdf`` drawn at four times human size; forward kinematics through that
skeleton at a quarter of its size gives our body's joints (:data:`solver.person.JOINTS`).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from solver.errors import ScenarioError
from solver.person import JOINTS

# Built-in clips: name → file under pybullet_data/data/motions/.
CLIPS = {
    "mocap:walk": "humanoid3d_walk.txt",
    "mocap:run": "humanoid3d_run.txt",
    "mocap:punch": "humanoid3d_punch.txt",
    "mocap:kick": "humanoid3d_kick.txt",
    "mocap:spinkick": "humanoid3d_spinkick.txt",
    "mocap:jump": "humanoid3d_jump.txt",
    "mocap:dance_a": "humanoid3d_dance_a.txt",
    "mocap:dance_b": "humanoid3d_dance_b.txt",
    "mocap:turn_left": "walker/turn_left0.txt",
    "mocap:turn_right": "walker/turn_right0.txt",
}
CLIP_PACKAGE = "pybullet"

# DeepMimic's humanoid (humanoid/humanoid.urdf): its joint origins [m], in the parent link's
# frame (y up, x forward, z to the right), already at a quarter of the file's size, the size
# at which the clips' root positions are recorded.
SKELETON_SCALE = 0.25
CHEST = SKELETON_SCALE * np.array([0.0, 0.944604, 0.0])  # root → chest
NECK = SKELETON_SCALE * np.array([0.0, 0.895576, 0.0])  # chest → neck
HEAD = SKELETON_SCALE * np.array([0.0, 0.7, 0.0])  # neck → the centre of the neck link's head sphere
SHOULDER_RIGHT = SKELETON_SCALE * np.array([-0.0962, 0.974, 0.73244])  # chest → right shoulder
SHOULDER_LEFT = SKELETON_SCALE * np.array([-0.0962, 0.974, -0.73244])  # chest → left shoulder
ELBOW = SKELETON_SCALE * np.array([0.0, -1.099152, 0.0])  # shoulder → elbow
WRIST = SKELETON_SCALE * np.array([0.0, -1.035788, 0.0])  # elbow → wrist (a fixed joint)

# Columns of a clip's frame (44 numbers): the frame's duration [s], the root's position (3),
# then each joint's local rotation, a quaternion [w, x, y, z] for a spherical joint and one
# angle about the link's z [rad] for a knee or an elbow, in this order: root, chest, neck, right
# hip, right knee, right ankle, right shoulder, right elbow, left hip, left knee, left ankle,
# left shoulder, left elbow.
FRAME_LENGTH = 44
ROOT_POSITION = slice(1, 4)
ROOT_ROTATION = slice(4, 8)
CHEST_ROTATION = slice(8, 12)
NECK_ROTATION = slice(12, 16)
RIGHT_SHOULDER_ROTATION = slice(25, 29)
RIGHT_ELBOW_ANGLE = 29
LEFT_SHOULDER_ROTATION = slice(39, 43)
LEFT_ELBOW_ANGLE = 43

# DeepMimic (x forward, y up, z right) → the recording's frame (x forward, y left, z up):
# (x, y, z) → (x, −z, y), a proper rotation.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True, eq=False)
class Track:
    """Recorded joint positions in the recording's own frame.

    Attributes:
        names: (J,) the joints recorded, names of :data:`solver.person.JOINTS`.
        times: (F,) each frame's time [s], the first 0, strictly increasing, F ≥ 2.
        positions: (F, J, 3) each joint at each frame [m].
        heading: (F,) the head's heading about z at each frame [rad], unwrapped (no jump of 2π
            between frames); zeros when the recording cannot tell it.
    """

    names: tuple[str, ...]
    times: np.ndarray
    positions: np.ndarray
    heading: np.ndarray

    @property
    def duration(self) -> float:
        """[s] from the first frame to the last."""
        return float(self.times[-1])

    @property
    def root(self) -> int:
        """Index of the root joint: the pelvis, or the first joint when the pelvis is not recorded."""
        return self.names.index("pelvis") if "pelvis" in self.names else 0

    @property
    def head(self) -> int:
        """Index of the joint the eyes follow: the head, or the root when the head is not recorded."""
        return self.names.index("head") if "head" in self.names else self.root


def _rotations(quaternions: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotation matrices of (F, 4) quaternions [w, x, y, z] (normalised here)."""
    w, x, y, z = (quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=1,
    )


def _about_z(angles: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations by (F,) ``angles`` [rad] about z."""
    c, s = np.cos(angles), np.sin(angles)
    zero, one = np.zeros_like(angles), np.ones_like(angles)
    return np.stack(
        [np.stack([c, -s, zero], axis=-1), np.stack([s, c, zero], axis=-1), np.stack([zero, zero, one], axis=-1)],
        axis=1,
    )


def rotation_about_z(angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` [rad] about z."""
    return _about_z(np.array([angle]))[0]


def clip_track(frames: np.ndarray) -> Track:
    """Our body's joints along a DeepMimic clip, by forward kinematics through its skeleton.

    Args:
        frames: (F, 44) the clip's frames (layout: ``FRAME_LENGTH`` and the column constants).
    """
    times = np.concatenate([[0.0], np.cumsum(frames[:-1, 0])])
    # Each link's rotation in the clip's frame, (F, 3, 3); each joint's position, (F, 3).
    R_root = _rotations(frames[:, ROOT_ROTATION])
    pelvis = frames[:, ROOT_POSITION]
    R_chest = R_root @ _rotations(frames[:, CHEST_ROTATION])
    chest = pelvis + R_root @ CHEST
    R_neck = R_chest @ _rotations(frames[:, NECK_ROTATION])
    neck = chest + R_chest @ NECK
    head = neck + R_neck @ HEAD
    joints = {"head": head, "neck": neck, "pelvis": pelvis}
    for side, shoulder_offset, rotation, angle in (
        ("right", SHOULDER_RIGHT, RIGHT_SHOULDER_ROTATION, RIGHT_ELBOW_ANGLE),
        ("left", SHOULDER_LEFT, LEFT_SHOULDER_ROTATION, LEFT_ELBOW_ANGLE),
    ):
        R_shoulder = R_chest @ _rotations(frames[:, rotation])
        joints[f"shoulder_{side}"] = chest + R_chest @ shoulder_offset
        joints[f"elbow_{side}"] = joints[f"shoulder_{side}"] + R_shoulder @ ELBOW
        R_elbow = R_shoulder @ _about_z(frames[:, angle])
        joints[f"wrist_{side}"] = joints[f"elbow_{side}"] + R_elbow @ WRIST
    positions = np.stack([joints[name] for name in JOINTS], axis=1) @ Y_UP_TO_Z_UP.T  # (F, J, 3)
    # The recording's frame has its origin on the floor below the root's first frame.
    positions -= positions[0, JOINTS.index("pelvis")] * [1.0, 1.0, 0.0]
    facing = (Y_UP_TO_Z_UP @ R_neck)[:, :, 0]  # the head's forward axis (its link's x), (F, 3)
    heading = np.unwrap(np.arctan2(facing[:, 1], facing[:, 0]))
    return _frozen(Track(JOINTS, times, positions, heading))


def _frozen(track: Track) -> Track:
    for array in (track.times, track.positions, track.heading):
        array.flags.writeable = False
    return track


def clip_path(name: str, field: str = "human.recording.file") -> Path:
    """Where the installed ``pybullet`` package keeps the clip ``name`` (a key of :data:`CLIPS`).

    Raises:
        ScenarioError: an unknown name, the package not installed, or the file not where it should be.
    """
    if name not in CLIPS:
        raise ScenarioError(field, f"unknown clip {name!r}; built-in clips: {', '.join(CLIPS)}")
    try:
        import pybullet_data
    except ImportError:
        raise ScenarioError(
            field, f"the built-in clips come with the {CLIP_PACKAGE} package: pip install '{CLIP_PACKAGE}>=3.2'"
        ) from None
    path = Path(pybullet_data.getDataPath()) / "data" / "motions" / CLIPS[name]
    if not path.is_file():
        raise ScenarioError(field, f"clip {name!r} is not in the installed {CLIP_PACKAGE} package (looked for {path})")
    return path


def load_clip(name: str, field: str = "human.recording.file") -> Track:
    """The built-in clip ``name`` as a track, parsed once per process.

    Raises:
        ScenarioError: (``field``) see :func:`clip_path`, or a file that is not a clip.
    """
    path = clip_path(name, field)
    try:
        return _clip(str(path))
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ScenarioError(field, f"cannot read clip {name!r} from {path}: {error}") from None


@functools.cache
def _clip(path: str) -> Track:
    frames = np.array(json.loads(Path(path).read_text())["Frames"], dtype=float)
    if frames.ndim != 2 or frames.shape[1] != FRAME_LENGTH or len(frames) < 2:
        raise ValueError(f"expected two or more frames of {FRAME_LENGTH} numbers, got an array of shape {frames.shape}")
    if not np.all(np.isfinite(frames)) or np.any(frames[:-1, 0] <= 0.0):
        raise ValueError("expected finite numbers and a positive duration for every frame but the last")
    return clip_track(frames)


def load_csv(path: str | Path, names: tuple[str, ...], field: str = "human.recording.file") -> Track:
    """A CSV recording: one row per frame, ``t`` [s] then x y z [m] of every joint in ``names``'
    order; a first row that does not start with a number is a header. Times are taken from the
    first row's (the first frame is at 0). Parsed once per file version (path, size, mtime).

    Raises:
        ScenarioError: (``field``) a file that cannot be read, a row of another length, a value
            that is not a finite number, times that do not increase, fewer than two rows.
    """
    path = Path(path)
    try:
        stat = path.stat()
    except OSError as error:
        raise ScenarioError(field, f"cannot read recording {str(path)!r}: {error.strerror}") from None
    return _csv(str(path), stat.st_size, stat.st_mtime_ns, tuple(names), field)


@functools.lru_cache(maxsize=32)
def _csv(path: str, _size: int, _mtime: int, names: tuple[str, ...], field: str) -> Track:
    try:
        lines = Path(path).read_text().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, "strerror", None) or str(error)
        raise ScenarioError(field, f"cannot read recording {path!r}: {reason}") from None
    if unknown := [n for n in names if n not in JOINTS]:
        raise ScenarioError(field, f"unknown joints {unknown}; known: {', '.join(JOINTS)}")
    columns = 1 + 3 * len(names)
    rows, line_numbers = [], []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split(",")]
        if not rows and not line_numbers and not _is_number(cells[0]):
            line_numbers.append(0)  # a header: skipped
            continue
        where = f"{path!r} line {number}"
        if len(cells) != columns:
            raise ScenarioError(
                field,
                f"{where}: expected {columns} columns (t, then x y z of {', '.join(names)}), got {len(cells)}",
            )
        try:
            row = [float(c) for c in cells]
        except ValueError:
            raise ScenarioError(field, f"{where}: expected numbers, got {line.strip()!r}") from None
        if not all(math.isfinite(v) for v in row):
            raise ScenarioError(field, f"{where}: expected finite numbers, got {line.strip()!r}")
        if rows and row[0] <= rows[-1][0]:
            raise ScenarioError(field, f"{where}: t = {row[0]:g} s is not after the previous row's {rows[-1][0]:g} s")
        rows.append(row)
        line_numbers.append(number)
    if len(rows) < 2:
        raise ScenarioError(field, f"{path!r}: a recording needs at least two rows of numbers, got {len(rows)}")
    data = np.array(rows)
    positions = data[:, 1:].reshape(len(rows), len(names), 3)
    return _frozen(Track(names, data[:, 0] - data[0, 0], positions, _shoulder_heading(names, positions)))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _shoulder_heading(names: tuple[str, ...], positions: np.ndarray) -> np.ndarray:
    """(F,) the heading about z [rad] the shoulders face (perpendicular to the right → left
    shoulder line), unwrapped; zeros without both shoulders."""
    if "shoulder_left" not in names or "shoulder_right" not in names:
        return np.zeros(len(positions))
    across = positions[:, names.index("shoulder_left")] - positions[:, names.index("shoulder_right")]
    return np.unwrap(np.arctan2(-across[:, 0], across[:, 1]))


def load_track(file: str, names: tuple[str, ...] | None, field: str = "human.recording.file") -> Track:
    """The track of a ``human.recording.file``: a built-in clip (``mocap:…``) or a CSV file
    whose columns follow ``names`` (``human.body``'s joint names, in their order).

    Raises:
        ScenarioError: (``field``) as :func:`load_clip` and :func:`load_csv`; a CSV without ``names``.
    """
    if file.startswith("mocap:"):
        return load_clip(file, field)
    if not names:
        raise ScenarioError(field, "a recording file needs human.body: its joint names give the file's columns")
    return load_csv(file, names, field)


@dataclass(frozen=True, eq=False)
class Recording:
    """A recorded person placed in the world and on the scenario's clock.

    With the track's root at ``r₀`` at its first frame, a recorded point ``p`` is at
    ``offset + Rz(yaw)·(p − r₀)`` in the world: the root's first frame is exactly at ``offset``.
    Scenario time ``t`` plays the track's time ``τ = rate·(t − start)``: before ``start`` the
    first frame, after the end the last frame (or, with ``loop``, the track again from its
    first frame).

    Attributes:
        track: the recorded joints.
        start: scenario time [s] at which the track starts.
        offset: (3,) where the root is at the first frame, world frame [m].
        yaw: the track's heading turned about z [rad].
        rate: playback speed (2 plays twice as fast).
        loop: after the end, play again (True) or hold the last frame (False).
    """

    track: Track
    start: float = 0.0
    offset: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    rate: float = 1.0
    loop: bool = False
    _positions: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        track = self.track
        R = rotation_about_z(self.yaw)
        placed = (track.positions - track.positions[0, track.root]) @ R.T + np.asarray(self.offset, float)
        placed.flags.writeable = False
        object.__setattr__(self, "_positions", placed)  # (F, J, 3) world frame [m]

    @classmethod
    def from_spec(
        cls, spec: dict[str, Any], body_names: list[str] | tuple[str, ...] | None = None, field: str = "human.recording"
    ) -> Recording:
        """The recording of a validated ``human.recording`` (:func:`solver.scenario.validate_recording`).

        Args:
            spec: ``file``, ``start`` [s], ``offset`` [m], ``yaw`` [deg], ``rate``, ``loop``.
            body_names: ``human.body``'s joint names in order: a CSV file's columns.

        Raises:
            ScenarioError: (``human.recording.file``) the file cannot be read, see :func:`load_track`.
        """
        track = load_track(spec["file"], tuple(body_names) if body_names else None, f"{field}.file")
        return cls(
            track,
            start=float(spec.get("start", 0.0)),
            offset=np.array(spec.get("offset", (0.0, 0.0, 0.0)), float),
            yaw=math.radians(spec.get("yaw", 0.0)),
            rate=float(spec.get("rate", 1.0)),
            loop=bool(spec.get("loop", False)),
        )

    @property
    def names(self) -> tuple[str, ...]:
        """The joints recorded."""
        return self.track.names

    @property
    def duration(self) -> float:
        """[s] of scenario time one play of the track lasts (before it holds or loops)."""
        return self.track.duration / self.rate

    @property
    def positions(self) -> np.ndarray:
        """(F, J, 3) every joint at every frame, world frame [m]."""
        return self._positions

    @property
    def root_height(self) -> float:
        """[m] the root's height at the first frame above the recording frame's z = 0 (for a
        clip, its floor): the floor lies this far below ``offset``."""
        return float(self.track.positions[0, self.track.root, 2])

    def _segment(self, t: float) -> tuple[int, float, bool, int]:
        """(frame i, fraction w ∈ [0, 1] toward frame i + 1, whether the track is moving, plays
        completed before this one) at time ``t`` [s]."""
        times = self.track.times
        tau = self.rate * (t - self.start)
        if tau < 0.0:
            return 0, 0.0, False, 0
        plays = 0
        if tau >= times[-1]:
            if not self.loop:
                return len(times) - 2, 1.0, False, 0
            plays = int(tau // times[-1])
            tau %= times[-1]
        i = min(int(np.searchsorted(times, tau, side="right")) - 1, len(times) - 2)
        return i, (tau - times[i]) / (times[i + 1] - times[i]), True, plays

    @property
    def stride(self) -> np.ndarray:
        """(3,) how far one play carries the root over the floor [m]: a looped walk or run goes on
        from where the last play ended, as a gait cycle does (the height is not carried)."""
        P, root = self._positions, self.track.root
        stride = P[-1, root] - P[0, root]
        return np.array([stride[0], stride[1], 0.0])

    def positions_at(self, t: float) -> np.ndarray:
        """(J, 3) the joints at scenario time ``t`` [s], world frame [m], in :attr:`names`' order."""
        i, w, _, plays = self._segment(t)
        P = self._positions
        return (1.0 - w) * P[i] + w * P[i + 1] + plays * self.stride

    def velocities_at(self, t: float) -> np.ndarray:
        """(J, 3) the joints' velocities at ``t`` [m/s]: the derivative of :meth:`positions_at`
        (from the right at a frame; zero before the start and while holding)."""
        i, _, moving, _ = self._segment(t)
        if not moving:
            return np.zeros((len(self.names), 3))
        P, times = self._positions, self.track.times
        return (P[i + 1] - P[i]) * (self.rate / (times[i + 1] - times[i]))

    def joints(self, t: float) -> dict[str, np.ndarray]:
        """The true body joints at scenario time ``t`` [s]: name → (3,) world position [m]."""
        return dict(zip(self.names, self.positions_at(t)))

    def velocities(self, t: float) -> dict[str, np.ndarray]:
        """The true joints' velocities at ``t``: name → (3,) [m/s], see :meth:`velocities_at`."""
        return dict(zip(self.names, self.velocities_at(t)))

    def head_motion(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """How the head has moved by ``t`` [s] since the first frame: its translation (3,) [m]
        and the (3, 3) rotation about z by its change of heading (for a clip, the head's own
        forward axis; for a CSV, the shoulders' facing; none without both shoulders)."""
        i, w, _, plays = self._segment(t)
        head = self.track.head
        P, heading = self._positions, self.track.heading
        translation = (1.0 - w) * P[i, head] + w * P[i + 1, head] - P[0, head] + plays * self.stride
        turn = (1.0 - w) * heading[i] + w * heading[i + 1] - heading[0]
        return translation, rotation_about_z(turn)

    def gaze_pose(self, t: float, eye: np.ndarray, gaze: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The eye position [m] and gaze direction at ``t``, from those at the first frame: the eye
        translated with the head, the gaze turned with the head's heading (:meth:`head_motion`)."""
        translation, turn = self.head_motion(t)
        return np.asarray(eye, float) + translation, turn @ np.asarray(gaze, float)
