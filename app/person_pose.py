"""The person of the live app as a pose: eyes, gaze, and optionally body joints and radii.

A pose is the dict ``PUT /api/human`` takes and ``GET /api/human`` gives (``eye``, ``gaze``,
``body``, ``radii``; docs/api.md). Here: the frame the 3D page's person gizmo sits in, the
rigid move that gizmo makes, a standing body made up around the eyes (the Person folder's
*body* switch on a person who has none), and the walk the folder's button plays. Pure
functions, no session or UI.
"""

from __future__ import annotations

import numpy as np

from solver.errors import ScenarioError

_UP = np.array([0.0, 0.0, 1.0])
# A standing man around his eyes [m]: (forward, left, up) of each joint, the head's centre
# behind the eyes, the forearms a little forward, the neck joint low enough that the torso's
# capsule (radius 0.194 m) starts below the chin.
STANDING = {
    "head": (-0.08, 0.0, 0.0),
    "neck": (-0.08, 0.0, -0.3),
    "pelvis": (-0.08, 0.0, -0.72),
    "shoulder_left": (-0.08, 0.19, -0.28),
    "elbow_left": (-0.06, 0.22, -0.53),
    "wrist_left": (0.1, 0.21, -0.7),
    "shoulder_right": (-0.08, -0.19, -0.28),
    "elbow_right": (-0.06, -0.22, -0.53),
    "wrist_right": (0.1, -0.21, -0.7),
}
WALK_SPEED = 0.5  # [m/s] the walk's pace: a coworker stepping up to the bench
WALK_STOP = 0.35  # [m] the walk ends with the person's root this far from the target, horizontally
WALK_PAUSE = 2.0  # [s] how long the person stands there before walking away
MIN_WALK = 0.1  # [m] a shorter walk is refused


def facing(pose: dict) -> np.ndarray:
    """The horizontal unit direction the person faces: from the shoulders when both are known,
    else the gaze's horizontal part, else +x."""
    body = pose.get("body", {})
    if "shoulder_left" in body and "shoulder_right" in body:
        ahead = np.cross(np.subtract(body["shoulder_left"], body["shoulder_right"]), _UP)
    else:
        ahead = np.array([*pose["gaze"][:2], 0.0], float)
    ahead[2] = 0.0
    norm = np.linalg.norm(ahead)
    return ahead / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])


def root(pose: dict) -> np.ndarray:
    """Where the person's gizmo sits [m]: the pelvis, else the mean of the body's joints, else
    where a standing person's pelvis would be below the eyes."""
    body = pose.get("body", {})
    if "pelvis" in body:
        return np.array(body["pelvis"], float)
    if body:
        return np.mean([body[name] for name in body], axis=0)
    return _standing_point(np.asarray(pose["eye"], float), facing(pose), STANDING["pelvis"])


def frame(pose: dict) -> tuple[np.ndarray, np.ndarray]:
    """The person gizmo's pose: :func:`root` and the wxyz of the yaw that turns +x onto :func:`facing`."""
    ahead = facing(pose)
    half = 0.5 * np.arctan2(ahead[1], ahead[0])
    return root(pose), np.array([np.cos(half), 0.0, 0.0, np.sin(half)])


def _yaw(wxyz: np.ndarray) -> float:
    """The heading [rad] of the frame's +x axis, projected on the floor."""
    w, x, y, z = np.asarray(wxyz, float) / np.linalg.norm(wxyz)
    return float(np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z)))


def moved(pose: dict, position: np.ndarray, wxyz: np.ndarray) -> dict:
    """The pose carried rigidly from its :func:`frame` to the gizmo pose (``position`` [m],
    ``wxyz``): translated, and turned about the vertical by the change of heading (a person
    stays upright, whatever else the rotation does)."""
    start, start_wxyz = frame(pose)
    angle = _yaw(wxyz) - _yaw(start_wxyz)
    c, s = np.cos(angle), np.sin(angle)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def carry(point) -> list[float]:
        return (np.asarray(position, float) + turn @ (np.asarray(point, float) - start)).tolist()

    out = {**pose, "eye": carry(pose["eye"]), "gaze": (turn @ np.asarray(pose["gaze"], float)).tolist()}
    if "body" in pose:
        out["body"] = {name: carry(p) for name, p in pose["body"].items()}
    return out


def _standing_point(eye: np.ndarray, ahead: np.ndarray, offset: tuple[float, float, float]) -> np.ndarray:
    forward, left, up = offset
    return eye + forward * ahead + left * np.cross(_UP, ahead) + up * _UP


def standing_body(pose: dict) -> dict[str, list[float]]:
    """A standing body around the pose's eyes, facing where it looks (:data:`STANDING`)."""
    eye, ahead = np.asarray(pose["eye"], float), facing(pose)
    return {name: _standing_point(eye, ahead, offset).tolist() for name, offset in STANDING.items()}


def walk(pose: dict, target: np.ndarray) -> list[dict]:
    """``human.motion`` entries: the person walks straight toward ``target`` [m] (horizontally)
    at :data:`WALK_SPEED` until :data:`WALK_STOP` from it, stands :data:`WALK_PAUSE`, and walks
    back to where it started.

    Raises:
        ScenarioError: the person is already within ``WALK_STOP + MIN_WALK`` of the target.
    """
    toward = np.asarray(target, float) - root(pose)
    toward[2] = 0.0
    distance = float(np.linalg.norm(toward)) - WALK_STOP
    if distance < MIN_WALK:
        raise ScenarioError(
            "human.motion", f"the person is already within {WALK_STOP + MIN_WALK:.1f} m of the arm; move them away"
        )
    duration = distance / WALK_SPEED
    velocity = (WALK_SPEED * toward / np.linalg.norm(toward)).tolist()
    return [
        {"from": 0.0, "to": duration, "velocity": velocity},
        {"from": duration + WALK_PAUSE, "to": 2 * duration + WALK_PAUSE, "velocity": [-v for v in velocity]},
    ]
