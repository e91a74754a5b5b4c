"""Recorded people: the built-in motion-capture clips, CSV recordings, their playback on the
scenario's clock and the validation of ``human.recording`` and ``human.sensor`` (docs/scenarios.md)."""

import json
import math
import sys

import numpy as np
import pytest

from solver import recording, scenario
from solver.errors import ScenarioError
from solver.person import JOINTS, PARTS
from solver.recording import CLIPS, Recording, load_clip
from tests.conftest import Q_HOME

EYE, GAZE = [1.6, -0.9, 0.6], [-1.0, 0.0, -0.2]
NAMES = ("head", "neck", "pelvis", "shoulder_left", "shoulder_right", "wrist_right")
CLIP_NAMES = ("mocap:walk", "mocap:run", "mocap:punch")


def joint(track, name):
    return track.positions[:, track.names.index(name)]


def human(**keys):
    return {"eye": EYE, "gaze": GAZE, **keys}


def write_csv(path, times, positions, header=True):
    """A CSV recording: t, then x y z of every joint of ``NAMES`` [m]."""
    rows = np.column_stack([times, np.asarray(positions).reshape(len(times), -1)])
    columns = ["t", *(f"{name}_{axis}" for name in NAMES for axis in "xyz")]
    np.savetxt(path, rows, delimiter=",", header=",".join(columns) if header else "", comments="")
    return str(path)


def csv_body(positions):
    """The body of the recording's first frame, listed in JOINTS' order."""
    return {name: positions[0][i].tolist() for i, name in enumerate(NAMES)}


@pytest.fixture
def csv_recording(tmp_path):
    """A small CSV recording at irregular times and its positions, (F, J, 3) [m]."""
    rng = np.random.default_rng(3)
    times = np.array([0.2, 0.3, 0.45, 0.7, 1.2])  # the first row is the recording's t = 0
    start = np.array([[1.2, -0.8, 0.6], [1.2, -0.8, 0.45], [1.2, -0.8, -0.05]])
    start = np.vstack([start, [[1.2, -0.6, 0.4], [1.2, -1.0, 0.4], [1.3, -1.05, 0.0]]])
    positions = start + rng.uniform(-0.05, 0.05, (len(times), len(NAMES), 3))
    return write_csv(tmp_path / "person.csv", times, positions), times - times[0], positions


# --- the clips ----------------------------------------------------------------------------------


def test_the_clip_frames_give_the_joints_pybullet_itself_computes():
    """Forward kinematics of the clips against pybullet's own, on DeepMimic's skeleton at the
    clips' scale: the frame layout (which numbers rotate which joint) and the skeleton's offsets."""
    pybullet = pytest.importorskip("pybullet")
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient

    client = BulletClient(connection_mode=pybullet.DIRECT)
    urdf = f"{pybullet_data.getDataPath()}/humanoid/humanoid.urdf"
    humanoid = client.loadURDF(urdf, globalScaling=0.25)
    names = [client.getJointInfo(humanoid, j)[1].decode() for j in range(client.getNumJoints(humanoid))]
    # Where each joint's rotation sits in a frame (the reader in pybullet_envs/deep_mimic agrees).
    columns = {"chest": 8, "neck": 12, "right_hip": 16, "right_ankle": 21, "right_shoulder": 25}
    columns |= {"left_hip": 30, "left_ankle": 35, "left_shoulder": 39}
    angles = {"right_knee": 20, "right_elbow": 29, "left_knee": 34, "left_elbow": 43}
    for clip in CLIP_NAMES:
        frames = np.array(json.loads(recording.clip_path(clip).read_text())["Frames"])
        track = load_clip(clip)
        ground = frames[0, 1:4] @ recording.Y_UP_TO_Z_UP.T * [1.0, 1.0, 0.0]
        for f in (0, len(frames) // 3, len(frames) - 1):
            w, x, y, z = frames[f, 4:8]
            client.resetBasePositionAndOrientation(humanoid, frames[f, 1:4].tolist(), [x, y, z, w])
            for name, c in columns.items():  # pybullet's quaternions are [x, y, z, w]
                client.resetJointStateMultiDof(humanoid, names.index(name), [*frames[f, c + 1 : c + 4], frames[f, c]])
            for name, c in angles.items():
                client.resetJointStateMultiDof(humanoid, names.index(name), [frames[f, c]])

            def link(name, origin=4):  # 4: the joint's frame; 0: the link's centre (the neck's: the head)
                state = client.getLinkState(humanoid, names.index(name), computeForwardKinematics=True)
                return np.array(state[origin])

            theirs = {"pelvis": np.array(client.getBasePositionAndOrientation(humanoid)[0])}
            theirs |= {"neck": link("neck"), "head": link("neck", 0)}
            for side in ("left", "right"):
                theirs |= {f"{part}_{side}": link(f"{side}_{part}") for part in ("shoulder", "elbow", "wrist")}
            for name in JOINTS:
                expected = recording.Y_UP_TO_Z_UP @ theirs[name] - ground
                np.testing.assert_allclose(joint(track, name)[f], expected, atol=1e-6, err_msg=f"{clip} {name} {f}")
    client.disconnect()


@pytest.mark.parametrize("clip", CLIPS)
def test_every_clip_is_a_rigid_person_of_human_size_facing_x_at_its_first_frame(clip):
    track = load_clip(clip)
    assert track.names == JOINTS and track.times[0] == 0.0 and np.all(np.diff(track.times) > 0)
    index = {name: i for i, name in enumerate(track.names)}
    lengths = {
        part: np.linalg.norm(track.positions[:, index[b]] - track.positions[:, index[a]], axis=1)
        for part, _, a, b in PARTS
        if a != b
    }
    for part, length in lengths.items():  # one skeleton: the parts keep their lengths
        bent = 0.03 if part == "torso" else 1e-9  # the torso bends at the chest joint
        np.testing.assert_allclose(length, length[0], atol=bent, err_msg=part)
    # A small adult: neck to head centre, torso, upper arm, forearm [m]
    assert 0.15 < lengths["neck"][0] < 0.25 and 0.4 < lengths["torso"][0] < 0.6
    assert 0.25 < lengths["upper_arm_left"][0] < 0.35 and 0.22 < lengths["forearm_right"][0] < 0.3
    shoulders = joint(track, "shoulder_left") - joint(track, "shoulder_right")
    assert 0.3 < np.linalg.norm(shoulders[0]) < 0.42
    # Facing +x at the first frame (z up): the left shoulder at +y, the right at −y, across y.
    assert joint(track, "shoulder_left")[0, 1] > 0.05 and joint(track, "shoulder_right")[0, 1] < -0.05
    assert abs(shoulders[0, 0]) < math.sin(math.radians(10)) * np.linalg.norm(shoulders[0])  # the chest within 10°
    # The root starts above the origin, at its recorded height; the head above it.
    np.testing.assert_allclose(joint(track, "pelvis")[0, :2], 0.0, atol=1e-12)
    assert 0.7 < joint(track, "pelvis")[0, 2] < 0.95
    assert np.all(joint(track, "head")[:, 2] > joint(track, "pelvis")[:, 2])


def test_the_walk_is_a_person_walking_along_x_at_a_walking_pace():
    track = load_clip("mocap:walk")
    head, pelvis = joint(track, "head"), joint(track, "pelvis")
    assert np.all((1.45 < head[:, 2]) & (head[:, 2] < 1.7))  # a small adult's head centre, upright
    assert np.all((0.8 < pelvis[:, 2]) & (pelvis[:, 2] < 0.9))
    travel = pelvis[-1] - pelvis[0]
    assert 0.9 < travel[0] / track.duration < 1.5  # [m/s]
    assert abs(travel[1]) < 0.05 and abs(travel[2]) < 0.02
    assert 1.0 < track.duration < 1.5


def test_the_run_is_faster_than_the_walk_and_the_punch_is_a_fast_reach():
    walk, run, punch = (load_clip(name) for name in CLIP_NAMES)

    def pace(track):
        return (joint(track, "pelvis")[-1, 0] - joint(track, "pelvis")[0, 0]) / track.duration

    assert pace(run) > 2.5 * pace(walk) and 3.0 < pace(run) < 4.5
    wrist = np.linalg.norm(np.diff(joint(punch, "wrist_right"), axis=0), axis=1) / np.diff(punch.times)
    assert 5.0 < wrist.max() < 10.0  # [m/s]: a punch, not a walk's swinging hand
    reach = np.linalg.norm(joint(punch, "wrist_right") - joint(punch, "shoulder_right"), axis=1)
    assert reach.max() > 0.5  # the arm stretched out


def test_a_clip_is_parsed_once_and_cannot_be_changed():
    track = load_clip("mocap:walk")
    assert load_clip("mocap:walk") is track
    with pytest.raises(ValueError):
        track.positions[0, 0, 0] = 1.0


# --- playback -----------------------------------------------------------------------------------


def test_offset_puts_the_root_first_frame_there_and_yaw_180_walks_along_minus_x():
    spec = {"file": "mocap:walk", "offset": [1.6, -0.9, 0.1], "yaw": 180.0, "start": 0.5}
    walk = Recording.from_spec(scenario.validate_recording(spec))
    np.testing.assert_allclose(walk.joints(0.0)["pelvis"], [1.6, -0.9, 0.1], atol=1e-12)
    np.testing.assert_allclose(walk.joints(0.5)["pelvis"], [1.6, -0.9, 0.1], atol=1e-12)
    travel = walk.joints(0.5 + walk.duration)["pelvis"] - walk.joints(0.5)["pelvis"]
    track = load_clip("mocap:walk")
    np.testing.assert_allclose(travel, -(joint(track, "pelvis")[-1] - joint(track, "pelvis")[0]), atol=1e-12)
    assert travel[0] < -1.0
    # turned about z: heights as recorded, the head 0.63 m above the pelvis (the clip's)
    first = walk.joints(0.0)
    height = joint(track, "head")[0, 2] - joint(track, "pelvis")[0, 2]
    assert first["head"][2] - first["pelvis"][2] == pytest.approx(height)
    assert walk.root_height == pytest.approx(joint(track, "pelvis")[0, 2])
    # facing −x, the person's left is at −y
    assert first["shoulder_left"][1] < -0.9 < first["shoulder_right"][1]


def test_start_rate_hold_and_loop_follow_their_closed_forms():
    track = load_clip("mocap:punch")
    base = Recording(track)
    start, rate = 0.7, 1.6
    late = Recording(track, start=start, rate=rate)
    looped = Recording(track, start=start, rate=rate, loop=True)
    assert late.duration == pytest.approx(track.duration / rate)
    for t in (-1.0, 0.0, start):  # before the start: the first frame, at rest
        np.testing.assert_array_equal(late.positions_at(t), late.positions[0])
        np.testing.assert_array_equal(late.velocities_at(t - 1e-9), 0.0)
    for tau in (np.arange(37) + 0.5) / 37 * track.duration:  # τ = rate·(t − start), away from the wrap
        t = start + tau / rate
        np.testing.assert_allclose(late.positions_at(t), base.positions_at(tau), atol=1e-12)
        np.testing.assert_allclose(late.velocities_at(t), rate * base.velocities_at(tau), atol=1e-9)
        for k in (1, 3):  # a loop plays again, each play carried on by the root's stride over the floor
            expected = late.positions_at(t) + k * looped.stride
            np.testing.assert_allclose(looped.positions_at(t + k * late.duration), expected, atol=1e-9)
    for t in (start + late.duration + 1e-9, start + late.duration + 5.0):  # after the end: the last frame, at rest
        np.testing.assert_array_equal(late.positions_at(t), late.positions[-1])
        np.testing.assert_array_equal(late.velocities_at(t), 0.0)
    assert np.abs(looped.velocities_at(start + late.duration + 0.1)).max() > 0.1  # a loop keeps moving
    P, root = looped.positions, track.root
    np.testing.assert_allclose(looped.stride, [*(P[-1, root] - P[0, root])[:2], 0.0])  # the height is not carried


def test_a_looped_walk_goes_on_walking():
    """The walk cycle looped: the pelvis advances every play by one stride, with no jump back."""
    walk = Recording(load_clip("mocap:walk"), loop=True)
    times = np.arange(0.0, 4 * walk.duration, 0.01)
    pelvis = np.array([walk.joints(t)["pelvis"] for t in times])
    assert np.abs(np.diff(pelvis[:, 0])).max() < 0.03  # no jump back at a wrap (≤ 3 m/s over 10 ms)
    assert pelvis[-1, 0] - pelvis[0, 0] > 3.5 * walk.stride[0] > 3.5 * 1.0


@pytest.mark.parametrize("clip", CLIP_NAMES)
def test_velocities_are_the_derivative_of_the_joints(clip):
    rng = np.random.default_rng(7)
    played = Recording(load_clip(clip), start=0.3, offset=np.array([1.0, -0.5, 0.2]), yaw=math.radians(30), rate=1.7)
    times = played.start + played.track.times / played.rate
    h = 1e-6
    for i in rng.integers(0, len(times) - 1, 12):  # inside a frame interval, away from its ends
        t = times[i] + rng.uniform(0.1, 0.9) * (times[i + 1] - times[i])
        velocities = played.velocities(t)
        ahead, behind = played.joints(t + h), played.joints(t - h)
        for name in JOINTS:
            np.testing.assert_allclose(velocities[name], (ahead[name] - behind[name]) / (2 * h), atol=1e-5, rtol=1e-6)


def test_the_eyes_follow_the_head_and_the_gaze_turns_with_it(tmp_path):
    # A CSV person facing +x (shoulders across y) who backs 1 m along −x while turning a quarter
    # to the left (facing +y at the end: the left shoulder at −x, the right at +x).
    times = np.array([0.0, 1.0])
    first = np.array([[1.6, -0.9, 1.6], [1.6, -0.9, 1.45], [1.6, -0.9, 0.9], [1.6, -0.7, 1.4], [1.6, -1.1, 1.4]])
    last = np.array([[0.6, -0.9, 1.6], [0.6, -0.9, 1.45], [0.6, -0.9, 0.9], [0.4, -0.9, 1.4], [0.8, -0.9, 1.4]])
    wrist = [[1.6, -1.1, 1.0]], [[0.4, -0.9, 1.0]]
    positions = np.stack([np.vstack([first, wrist[0]]), np.vstack([last, wrist[1]])])
    file = write_csv(tmp_path / "turn.csv", times, positions)
    values = scenario.validate_human(human(body=csv_body(positions), recording={"file": file}))
    person = Recording.from_spec(values["recording"], list(values["body"]))
    gaze = np.array([0.0, 1.0, -0.2])  # at the first frame: looking to the left
    eye, turned = person.gaze_pose(0.5, EYE, gaze)
    np.testing.assert_allclose(eye, np.array(EYE) + [-0.5, 0.0, 0.0], atol=1e-12)
    half = math.radians(45)  # the heading is interpolated as the positions are
    np.testing.assert_allclose(turned, [-math.sin(half), math.cos(half), -0.2], atol=1e-12)
    translation, turn = person.head_motion(1.0)
    np.testing.assert_allclose(translation, [-1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(turn @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-12)
    # a clip: the walk's head sways a little about its heading, turned with the yaw
    walk = Recording.from_spec(scenario.validate_recording({"file": "mocap:walk", "yaw": 180.0}))
    for t in np.linspace(0.0, walk.duration, 9):
        translation, turn = walk.head_motion(t)
        np.testing.assert_allclose(translation, walk.joints(t)["head"] - walk.joints(0.0)["head"], atol=1e-12)
        assert abs(math.degrees(math.atan2(turn[1, 0], turn[0, 0]))) < 20.0


# --- CSV recordings -----------------------------------------------------------------------------


@pytest.mark.parametrize("header", [True, False])
def test_a_csv_recording_plays_its_frames_exactly_and_linearly_between(tmp_path, csv_recording, header):
    file, times, positions = csv_recording
    if not header:
        file = write_csv(tmp_path / "bare.csv", times, positions, header=False)
    values = scenario.validate_human(human(body=csv_body(positions), recording={"file": file}))
    assert values["recording"]["offset"] == positions[0][2].tolist()  # the body's pelvis, the first frame's
    person = Recording.from_spec(values["recording"], list(values["body"]))
    assert person.names == NAMES and person.duration == pytest.approx(times[-1])
    for t, frame in zip(times, positions):  # in the file's own frame: offset at the root, yaw 0
        np.testing.assert_allclose(person.positions_at(t), frame, atol=1e-12)
    for i in range(len(times) - 1):
        for w in (0.25, 0.5, 0.9):
            t = times[i] + w * (times[i + 1] - times[i])
            np.testing.assert_allclose(
                person.positions_at(t), (1 - w) * positions[i] + w * positions[i + 1], atol=1e-12
            )
            velocity = (positions[i + 1] - positions[i]) / (times[i + 1] - times[i])
            np.testing.assert_allclose(person.velocities_at(t), velocity, atol=1e-9)
    np.testing.assert_allclose(person.positions_at(50.0), positions[-1], atol=1e-12)


def test_a_csv_recording_moved_and_turned(csv_recording):
    file, times, positions = csv_recording
    spec = {"file": file, "offset": [0.0, 0.0, 0.0], "yaw": 90.0, "start": 2.0, "rate": 0.5}
    body = csv_body(positions)
    person = Recording.from_spec(scenario.validate_recording(spec, body=body), list(body))
    root = positions[:, NAMES.index("pelvis")]
    relative = positions[-1] - root[0]
    np.testing.assert_allclose(person.positions_at(2.0 + 2 * times[-1]), relative @ [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])


def test_a_changed_csv_file_is_read_again(tmp_path, csv_recording):
    file, times, positions = csv_recording
    first = recording.load_csv(file, NAMES)
    assert recording.load_csv(file, NAMES) is first
    write_csv(file, np.append(times, 9.0), np.concatenate([positions, positions[:1]]))  # one frame more
    assert not np.array_equal(recording.load_csv(file, NAMES).positions, first.positions)


# --- validation ---------------------------------------------------------------------------------


def test_a_validated_recording_and_sensor_have_every_default():
    values = scenario.validate_human(human(recording={"file": "mocap:walk"}, sensor={}))
    assert values["recording"] == {
        "file": "mocap:walk",
        "start": 0.0,
        "offset": [0.0, 0.0, 0.0],
        "yaw": 0.0,
        "rate": 1.0,
        "loop": False,
    }
    assert values["sensor"] == {"rate": 30.0, "noise": 0.0, "latency": 0.0, "dropout": 0.0, "seed": 0}
    body = {"pelvis": [1.2, -0.9, -0.05], "head": [1.2, -0.9, 0.62]}
    with_body = scenario.validate_human(human(body=body, recording={"file": "mocap:punch"}))
    assert with_body["recording"]["offset"] == body["pelvis"]
    # validated once, validated again: the same
    assert scenario.validate_human(dict(with_body)) == with_body
    # a scenario without the new keys means what it meant
    assert set(scenario.validate_human(human())) == {"beta", "approach", "model", "half_angle", "eye", "gaze"}


def test_the_gaze_term_gets_none_of_the_person_keys():
    data = {
        "name": "recorded",
        "q0": Q_HOME,
        "trajectory": {"duration": 0.2, "goal": {"offset": [0, 0, 0.02]}},
        "human": human(recording={"file": "mocap:walk", "offset": [1.6, -0.9, 0.0], "yaw": 180.0}, sensor={}),
    }
    checked = scenario.validate(data)
    assert set(checked.term_values()["human"]) == {"beta", "approach", "model", "half_angle"}
    assert "recording" in checked.data["human"] and "sensor" in checked.data["human"]


BAD_SENSORS = [
    ({"rate": 0.0}, "human.sensor.rate"),
    ({"rate": 2000.0}, "human.sensor.rate"),
    ({"noise": -0.01}, "human.sensor.noise"),
    ({"noise": 2.0}, "human.sensor.noise"),
    ({"latency": 3.0}, "human.sensor.latency"),
    ({"dropout": 1.0}, "human.sensor.dropout"),
    ({"dropout": -0.1}, "human.sensor.dropout"),
    ({"seed": -1}, "human.sensor.seed"),
    ({"seed": 1.5}, "human.sensor.seed"),
    ({"seed": True}, "human.sensor.seed"),
    ({"rate": float("nan")}, "human.sensor.rate"),
    ({"hz": 30}, "human.sensor.hz"),
]


@pytest.mark.parametrize(("sensor", "field"), BAD_SENSORS)
def test_a_sensor_out_of_range_is_refused_naming_the_key(sensor, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")) as error:
        scenario.validate_human(human(sensor=sensor))
    assert error.value.field == field


BAD_RECORDINGS = [
    ({"file": "mocap:moonwalk"}, "human.recording.file", "mocap:walk, mocap:run, mocap:punch"),
    ({"file": 3}, "human.recording.file", "string"),
    ({}, "human.recording.file", "required"),
    ({"file": "mocap:walk", "rate": 0.0}, "human.recording.rate", "above 0"),
    ({"file": "mocap:walk", "rate": 11.0}, "human.recording.rate", "10"),
    ({"file": "mocap:walk", "yaw": 400.0}, "human.recording.yaw", "360"),
    ({"file": "mocap:walk", "start": -1.0}, "human.recording.start", "0.0"),
    ({"file": "mocap:walk", "loop": "yes"}, "human.recording.loop", "true or false"),
    ({"file": "mocap:walk", "offset": [0.0, 0.0]}, "human.recording.offset", "3 numbers"),
    ({"file": "mocap:walk", "speed": 2}, "human.recording.speed", "unknown key"),
    ({"file": "mocap:walk", "offset": [99.5, 0.0, 0.0]}, "human.recording.file", "beyond"),
]


@pytest.mark.parametrize(("spec", "field", "message"), BAD_RECORDINGS)
def test_a_bad_recording_is_refused_naming_the_key(spec, field, message):
    with pytest.raises(ScenarioError, match=message) as error:
        scenario.validate_human(human(recording=spec))
    assert error.value.field == field


def bad_file(tmp_path, text):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    return str(path)


def row(t, value=0.5):
    return ",".join([str(t), *[str(value)] * (3 * len(NAMES))])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (f"{row(0)}\n{row(1)[:-4]}\n", "line 2: expected 19 columns"),
        (f"t,x\n{row(0)}\n{row(1)},0.5\n", "line 3: expected 19 columns"),
        (f"{row(0)}\n{row(1, 'nan')}\n", "line 2: expected finite numbers"),
        (f"{row(0)}\n{row(1, 'inf')}\n", "line 2: expected finite numbers"),
        (f"{row(0)}\n{row(1, 'abc')}\n", "line 2: expected numbers"),
        (f"{row(0)}\n{row(1)}\n{row(1)}\n", "line 3: t = 1 s is not after"),
        (f"{row(0)}\n{row(1)}\n{row(0.5)}\n", "line 3: t = 0.5 s is not after"),
        (f"t,x\n{row(0)}\n", "at least two rows"),
        ("", "at least two rows"),
    ],
)
def test_a_bad_csv_is_refused_naming_the_file_field(tmp_path, text, message):
    body = {name: [0.5, 0.5, 0.5] for name in NAMES}
    with pytest.raises(ScenarioError, match=message) as error:
        scenario.validate_human(human(body=body, recording={"file": bad_file(tmp_path, text)}))
    assert error.value.field == "human.recording.file"


def test_a_missing_or_unreadable_file_is_refused(tmp_path):
    body = {name: [0.5, 0.5, 0.5] for name in NAMES}
    for file, message in ((tmp_path / "absent.csv", "cannot read recording"), (tmp_path, "cannot read recording")):
        with pytest.raises(ScenarioError, match=message) as error:
            scenario.validate_human(human(body=body, recording={"file": str(file)}))
        assert error.value.field == "human.recording.file"
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(ScenarioError, match="cannot read recording") as error:
        scenario.validate_human(human(body=body, recording={"file": str(binary)}))


def test_a_recording_file_needs_a_body_in_the_joints_order(csv_recording):
    file, _, positions = csv_recording
    with pytest.raises(ScenarioError, match="needs human.body") as error:
        scenario.validate_human(human(recording={"file": file}))
    assert error.value.field == "human.recording.file"
    shuffled = dict(reversed(csv_body(positions).items()))
    with pytest.raises(ScenarioError, match="in the order head, neck") as error:
        scenario.validate_human(human(body=shuffled, recording={"file": file}))
    assert error.value.field == "human.body"
    # a clip brings its own joints: any order will do
    scenario.validate_human(human(body=shuffled, recording={"file": "mocap:walk"}))


def test_a_recording_stretching_a_part_is_refused(tmp_path, csv_recording):
    _, times, positions = csv_recording
    stretched = positions.copy()
    stretched[2, NAMES.index("shoulder_left")] += [0.0, 1.5, 0.0]
    file = write_csv(tmp_path / "stretched.csv", times, stretched)
    with pytest.raises(ScenarioError, match=r"shoulder_left is 1.\d+ m from neck at t = 0.25 s") as error:
        scenario.validate_human(human(body=csv_body(positions), recording={"file": file}))
    assert error.value.field == "human.recording.file"


def test_a_recording_replaces_motion_and_needs_a_person():
    motion = [{"from": 0.0, "to": 1.0, "velocity": [0.1, 0.0, 0.0]}]
    with pytest.raises(ScenarioError, match="replaces motion") as error:
        scenario.validate_human(human(recording={"file": "mocap:walk"}, motion=motion))
    assert error.value.field == "human.recording"
    for key, value in (("recording", {"file": "mocap:walk"}), ("sensor", {})):
        with pytest.raises(ScenarioError, match="needs human.eye and human.gaze") as error:
            scenario.validate_human({key: value})
        assert error.value.field == f"human.{key}"
    # a sensor sees a person who moves by motion as well
    assert "sensor" in scenario.validate_human(human(motion=motion, sensor={"noise": 0.01}))


def test_without_pybullet_the_clips_say_which_package_provides_them(monkeypatch):
    monkeypatch.setitem(sys.modules, "pybullet_data", None)  # import fails
    with pytest.raises(ScenarioError, match="pybullet") as error:
        scenario.validate_human(human(recording={"file": "mocap:walk"}))
    assert error.value.field == "human.recording.file"
