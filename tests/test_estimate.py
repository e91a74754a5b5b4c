"""The estimate of the person and the simulated tracker (solver/estimate.py, solver/sensor.py)."""

import json

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from solver.errors import ScenarioError
from solver.estimate import PERSON_ACCELERATION, REASONS, PersonEstimate
from solver.person import JOINTS
from solver.sensor import Sensor
from tests.test_person import BODY

START = {name: np.array(p) for name, p in BODY.items()}
RATE = 30.0
SEEDS = range(10)
WALK = np.array([-0.6, 0.8, 0.0])  # 1 m/s toward the robot and across


def moved(offset: np.ndarray) -> dict[str, np.ndarray]:
    return {name: p + offset for name, p in START.items()}


def noisy(joints: dict[str, np.ndarray], rng: np.random.Generator, noise: float) -> dict[str, np.ndarray]:
    return {name: p + rng.normal(0.0, noise, 3) for name, p in joints.items()}


def velocities(estimate) -> np.ndarray:
    """(J, 3) [m/s] in the order of JOINTS."""
    return np.array([estimate.velocities[name] for name in JOINTS])


def track(offset, noise: float, seed: int, duration: float, rate: float = RATE):
    """Feeds a person moved by ``offset(t)`` [m], measured with ``noise`` [m] at ``rate`` [Hz];
    yields (t, the estimate at t) after each update."""
    rng = np.random.default_rng(seed)
    estimate = PersonEstimate(noise)
    for k in range(int(duration * rate) + 1):
        t = k / rate
        assert estimate.update(t, noisy(moved(offset(t)), rng, noise)) == {}
        yield t, estimate.predict(t)


# -- (a) closed forms ------------------------------------------------------------------------


def test_with_equal_models_the_covariance_settles_at_the_riccati_solution():
    q, noise, T = 0.5, 0.01, 1 / RATE  # [m²/s³], [m], [s]
    F = np.array([[1.0, T], [0.0, 1.0]])
    H = np.array([[1.0, 0.0]])

    def Q(dt):
        return q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])

    # The steady prior covariance of the Kalman filter solves the DARE with (Fᵀ, Hᵀ).
    prior = solve_discrete_are(F.T, H.T, Q(T), np.array([[noise**2]]))
    S = prior[0, 0] + noise**2
    gain = prior[:, 0] / S
    posterior = prior - np.outer(gain, prior[0])

    estimate = PersonEstimate(noise, steady_q=q, manoeuvre_q=q)
    for k in range(600):
        estimate.update(k * T, START)
    t = 599 * T
    for ahead in (0.0, T, 0.1, 0.37):
        expected = np.sqrt(posterior[0, 0])  # at the newest data: the age is uncertainty's term
        for name in JOINTS:
            assert estimate.predict(t + ahead).sigma[name] == pytest.approx(expected, rel=1e-9)
    # One measurement 1 mm off moves the estimate by the steady gain times the innovation.
    delta = np.array([1e-3, -2e-3, 0.5e-3])
    estimate.update(t + T, {**START, "elbow_left": START["elbow_left"] + delta})
    after = estimate.predict(t + T)
    np.testing.assert_allclose(after.positions["elbow_left"] - START["elbow_left"], gain[0] * delta, atol=1e-12)
    np.testing.assert_allclose(after.velocities["elbow_left"], gain[1] * delta, atol=1e-10)
    np.testing.assert_allclose(after.positions["head"], START["head"], atol=1e-12)


def reference_imm(times, measurements, noise, q, switch, start_speed_sigma):
    """A textbook IMM (Bar-Shalom, Li and Kirubarajan, "Estimation with Applications to Tracking
    and Navigation", 2001, ch. 11) for one joint, with loops and 2×2 matrices per axis; yields (t,
    position, velocity, covariances (3, 2, 2), the mixture's q = Σ μ_i q_i) after each measurement."""
    H, R = np.array([[1.0, 0.0]]), noise**2
    transition = np.array([[1 - switch, switch], [switch, 1 - switch]])
    z0 = measurements[0]
    x = [[np.array([z0[a], 0.0]) for a in range(3)] for _ in q]
    P = [[np.diag([R, start_speed_sigma**2]) for a in range(3)] for _ in q]
    mu = np.full(len(q), 1 / len(q))
    previous = times[0]

    def mixture(x, P, mu):
        mean = [sum(mu[j] * x[j][a] for j in range(len(q))) for a in range(3)]
        cov = [
            sum(mu[j] * (P[j][a] + np.outer(x[j][a] - mean[a], x[j][a] - mean[a])) for j in range(len(q)))
            for a in range(3)
        ]
        return np.array(mean), np.array(cov)

    mean, cov = mixture(x, P, mu)
    yield times[0], mean[:, 0], mean[:, 1], cov, mu @ q
    for t, z in zip(times[1:], measurements[1:]):
        T = t - previous
        previous = t
        F = np.array([[1.0, T], [0.0, 1.0]])
        c = transition.T @ mu
        w = transition * mu[:, None] / c[None, :]  # w[i, j]
        new_x, new_P, likelihood = [], [], np.ones(len(q))
        for j in range(len(q)):
            Q = q[j] * np.array([[T**3 / 3, T**2 / 2], [T**2 / 2, T]])
            xs, Ps = [], []
            for a in range(3):
                x0 = sum(w[i, j] * x[i][a] for i in range(len(q)))
                P0 = sum(w[i, j] * (P[i][a] + np.outer(x[i][a] - x0, x[i][a] - x0)) for i in range(len(q)))
                xp, Pp = F @ x0, F @ P0 @ F.T + Q
                S = (H @ Pp @ H.T)[0, 0] + R
                K = (Pp @ H.T)[:, 0] / S
                nu = z[a] - xp[0]
                xs.append(xp + K * nu)
                Ps.append((np.eye(2) - np.outer(K, H[0])) @ Pp)
                likelihood[j] *= np.exp(-0.5 * nu**2 / S) / np.sqrt(2 * np.pi * S)
            new_x.append(xs)
            new_P.append(Ps)
        x, P = new_x, new_P
        mu = c * likelihood / (c * likelihood).sum()
        mean, cov = mixture(x, P, mu)
        yield t, mean[:, 0], mean[:, 1], cov, mu @ q


def test_the_filter_is_the_textbook_imm_with_the_mode_probabilities_shared_by_the_axes():
    rng = np.random.default_rng(8)
    noise, q, switch, start_speed_sigma = 0.01, np.array([0.01, 1000.0]), 0.01, 2.0
    times = np.cumsum(rng.uniform(1 / 60, 1 / 15, 60))  # [s]
    walk = np.where(times[:, None] > times[20], (times[:, None] - times[20]) * WALK, 0.0)
    measurements = {name: START[name] + walk + rng.normal(0.0, noise, (60, 3)) for name in ("head", "wrist_left")}
    seen = {"head": np.ones(60, bool), "wrist_left": np.arange(60) % 3 != 1}  # the wrist misses a third
    estimate = PersonEstimate(
        noise, steady_q=q[0], manoeuvre_q=q[1], switch=switch, start_speed_sigma=start_speed_sigma
    )
    references = {
        name: list(reference_imm(times[seen[name]], m[seen[name]], noise, q, switch, start_speed_sigma))
        for name, m in measurements.items()
    }
    for k, t in enumerate(times):
        assert estimate.update(t, {name: m[k] for name, m in measurements.items() if seen[name][k]}) == {}
        for ahead in (0.0, 0.04):
            e = estimate.predict(t + ahead)
            for name, reference in references.items():
                t_seen, position, velocity, cov, q_mix = [r for r in reference if r[0] <= t][-1]
                dt = t + ahead - t_seen  # from the joint's newest data
                variance = cov[:, 0, 0]
                np.testing.assert_allclose(e.positions[name], position + dt * velocity, rtol=0, atol=1e-12)
                np.testing.assert_allclose(e.velocities[name], velocity, rtol=0, atol=1e-9)
                assert e.sigma[name] == pytest.approx(np.sqrt(variance.max()), rel=1e-9)


def test_a_noiseless_ramp_is_recovered_exactly_at_irregular_intervals():
    rng = np.random.default_rng(3)
    v = {name: rng.uniform(-1.0, 1.0, 3) for name in JOINTS}  # each joint its own velocity [m/s]
    estimate = PersonEstimate(0.0)
    t = 0.0
    for _ in range(300):
        assert estimate.update(t, {name: START[name] + v[name] * t for name in JOINTS}) == {}
        newest, t = t, t + rng.uniform(1 / 60, 1 / 15)
    for ahead in (0.0, 0.05, 0.3):
        e = estimate.predict(newest + ahead)
        assert e.age == pytest.approx(ahead, abs=1e-12)
        for name in JOINTS:
            np.testing.assert_allclose(e.velocities[name], v[name], atol=1e-6)
            np.testing.assert_allclose(e.positions[name], START[name] + v[name] * (newest + ahead), atol=1e-6)


def test_a_prediction_moves_each_joint_on_at_its_velocity_and_grows_its_uncertainty():
    rng = np.random.default_rng(0)
    estimate = PersonEstimate(0.01)
    for k in range(40):
        estimate.update(k / RATE, noisy(moved(WALK * k / RATE), rng, 0.01))
    now = estimate.predict(39 / RATE)
    later = estimate.predict(39 / RATE + 0.25)
    assert now.age == 0.0 and later.age == pytest.approx(0.25)
    for name in JOINTS:
        np.testing.assert_allclose(later.positions[name], now.positions[name] + 0.25 * now.velocities[name], atol=1e-12)
        np.testing.assert_array_equal(later.velocities[name], now.velocities[name])
        assert later.sigma[name] == now.sigma[name] > 0  # the filtered position's, at the newest data
        drift = 0.5 * PERSON_ACCELERATION * 0.25**2  # a person's acceleration over the age
        assert later.joint_uncertainty(name) == pytest.approx(now.joint_uncertainty(name) + drift, rel=1e-12)
    assert later.uncertainty == pytest.approx(now.uncertainty + 0.5 * PERSON_ACCELERATION * 0.25**2)


def test_the_person_s_velocity_is_the_mean_joint_velocity_and_the_estimate_serialises():
    assert PersonEstimate().predict(0.0) is None
    rng = np.random.default_rng(1)
    estimate = PersonEstimate(0.01)
    for k in range(20):
        estimate.update(k / RATE, noisy(moved(WALK * k / RATE), rng, 0.01))
    e = estimate.predict(0.7)
    mean = sum(e.velocities[name] for name in JOINTS) / len(JOINTS)
    np.testing.assert_allclose(e.velocity, mean, atol=1e-15)
    data = json.loads(json.dumps(e.as_dict()))
    assert data["speed"] == pytest.approx(np.linalg.norm(mean))
    assert data["positions"]["head"] == pytest.approx(e.positions["head"].tolist())
    assert data["sigma"] == e.sigma and data["age"] == e.age


# -- (b) the targets, with seeded noise --------------------------------------------------------


def standing(noise: float) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's speed (samples, J) and the person's (samples,) [m/s] after a 1 s settle, 10 seeds."""
    estimates = [e for seed in SEEDS for t, e in track(lambda t: np.zeros(3), noise, seed, 4.0) if t >= 1.0]
    joints = np.array([np.linalg.norm(velocities(e), axis=1) for e in estimates])
    return joints, np.array([np.linalg.norm(e.velocity) for e in estimates])


def test_a_person_standing_still_reads_under_0_1_m_s_per_joint_at_the_95th_percentile():
    joints, person = standing(0.01)
    assert np.percentile(joints, 95, axis=0).max() <= 0.1  # 0.064 m/s measured, the worst joint
    assert np.percentile(person, 95) <= 0.05  # 0.021 m/s: the mean over 9 joints is quieter


def test_with_3_cm_of_noise_a_standing_person_s_speed_toward_any_direction_stays_small():
    joints, person = standing(0.03)  # a speed bounds the speed toward every direction
    assert np.percentile(joints, 95) <= 0.15  # 0.12 m/s measured; single frames reach 4.5 m/s
    assert np.percentile(person, 95) <= 0.1  # 0.047 m/s; at most 0.5 m/s


def test_a_person_who_starts_walking_reads_within_10_percent_from_0_3_s_after_the_start():
    start = 2.0
    for seed in SEEDS:
        joint_errors = []
        for t, e in track(lambda t: WALK * max(t - start, 0.0), 0.01, seed, start + 2.0):
            if t >= start + 0.3 - 1e-9:  # the person's velocity: at most 0.066 m/s off measured
                assert np.linalg.norm(e.velocity - WALK) <= 0.1, (seed, t)
            if t >= start + 0.5 - 1e-9:
                joint_errors.append(np.linalg.norm(velocities(e) - WALK, axis=1))
        # each joint on its own, from 0.5 s after the start: 95 % of its readings within 10 %
        assert np.percentile(joint_errors, 95) <= 0.1, seed  # 0.07 m/s measured


# -- (c) outliers, order, latency ---------------------------------------------------------------


def test_a_single_jump_is_refused_counted_and_leaves_the_estimate_as_if_it_had_not_come():
    rng = np.random.default_rng(5)
    estimate, twin = PersonEstimate(0.01), PersonEstimate(0.01)
    for k in range(60):
        t = k / RATE
        data = noisy(moved(WALK * t), rng, 0.01)
        if k == 40:
            jumped = {**data, "wrist_left": data["wrist_left"] + [1.0, 0.0, 0.0]}
            assert estimate.update(t, jumped) == {"wrist_left": "jump"}
            twin.update(t, {name: p for name, p in data.items() if name != "wrist_left"})
        else:
            assert estimate.update(t, data) == {}
            twin.update(t, data)
        for ahead in (0.0, 0.02):
            a, b = estimate.predict(t + ahead), twin.predict(t + ahead)
            for name in JOINTS:
                np.testing.assert_array_equal(a.positions[name], b.positions[name])
                np.testing.assert_array_equal(a.velocities[name], b.velocities[name])
                assert a.sigma[name] == b.sigma[name]
    assert estimate.rejected == {"jump": 1, "out_of_order": 0, "reacquired": 0}


@pytest.mark.parametrize("rate", [15.0, 30.0, 60.0])
def test_a_punch_at_10_m_s_is_not_refused(rate):
    def reach(t, peak=10.0, duration=0.2):  # velocity peak·sin²(πt/duration): 1 m in 0.2 s
        s = np.clip(t, 0.0, duration)
        return peak * (s / 2 - duration / (4 * np.pi) * np.sin(2 * np.pi * s / duration))

    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        estimate = PersonEstimate(0.01)
        for k in range(int(2 * rate)):
            t = k / rate - 1.0
            data = {**START, "wrist_right": START["wrist_right"] + [reach(t), 0.0, 0.0]}
            assert estimate.update(t, noisy(data, rng, 0.01)) == {}


def test_a_joint_seen_at_one_new_place_three_times_in_a_row_is_reacquired_there():
    rng = np.random.default_rng(2)
    estimate = PersonEstimate(0.01)
    for k in range(30):
        estimate.update(k / RATE, noisy(START, rng, 0.01))
    # Far places that disagree with each other (a tracker's ghosts) stay refused.
    for k, offset in enumerate([[1.5, 0, 0], [0, 1.5, 0], [1.5, 0, 0], [0, 1.5, 0]]):
        data = noisy(START, rng, 0.01)
        data["head"] = data["head"] + offset
        assert estimate.update((30 + k) / RATE, data) == {"head": "jump"}
    # The same new place three times: the person really is there now.
    there = START["head"] + [-1.2, 0.0, 1.6]  # 2 m away
    reasons = []
    for k in range(34, 40):
        data = noisy(START, rng, 0.01)
        data["head"] = there + rng.normal(0.0, 0.01, 3)
        reasons.append(estimate.update(k / RATE, data).get("head"))
        if reasons[-1] == "reacquired":
            np.testing.assert_array_equal(estimate.predict(k / RATE).positions["head"], data["head"])
    assert reasons == ["jump", "jump", "reacquired", None, None, None]
    np.testing.assert_allclose(estimate.predict(39 / RATE).positions["head"], there, atol=0.03)
    assert estimate.rejected == {"jump": 6, "out_of_order": 0, "reacquired": 1}
    estimate.reset()
    assert estimate.rejected == dict.fromkeys(REASONS, 0) and estimate.predict(2.0) is None


def test_data_not_newer_than_the_newest_accepted_is_refused_as_out_of_order():
    rng = np.random.default_rng(4)
    estimate = PersonEstimate(0.01)
    for k in range(10):
        estimate.update(k / RATE, noisy(START, rng, 0.01))
    before = estimate.predict(0.5)
    assert estimate.update(9 / RATE, START) == dict.fromkeys(JOINTS, "out_of_order")
    assert estimate.update(0.1, {"head": START["head"] + 0.5}) == {"head": "out_of_order"}
    after = estimate.predict(0.5)
    assert after.positions.keys() == before.positions.keys()
    for name in JOINTS:
        np.testing.assert_array_equal(after.positions[name], before.positions[name])
    assert estimate.rejected == {"jump": 0, "out_of_order": 10, "reacquired": 0}


def test_an_absent_joint_is_predicted_and_a_new_one_starts_at_its_measurement():
    estimate = PersonEstimate(0.01)
    for k in range(30):
        t = k / RATE
        estimate.update(t, {name: p for name, p in moved(WALK * t).items() if name != "pelvis" or k < 20})
    e = estimate.predict(29 / RATE)
    assert e.positions.keys() == set(JOINTS)
    # the pelvis was last seen at 19/30 s; it has walked on since at its velocity, less sure
    np.testing.assert_allclose(e.velocities["pelvis"], WALK, atol=0.05)
    np.testing.assert_allclose(e.positions["pelvis"], START["pelvis"] + WALK * 29 / RATE, atol=0.02)
    assert e.ages["pelvis"] == pytest.approx(10 / RATE) and e.ages["head"] == 0.0
    assert (
        e.joint_uncertainty("pelvis") > e.joint_uncertainty("head") + 0.5 * PERSON_ACCELERATION * (10 / RATE) ** 2 / 2
    )
    assert e.uncertainty == e.joint_uncertainty("pelvis")
    e = PersonEstimate(0.01)
    e.update(0.0, {"head": START["head"]})
    first = e.predict(0.0)
    assert list(first.positions) == ["head"]
    np.testing.assert_array_equal(first.positions["head"], START["head"])
    np.testing.assert_array_equal(first.velocities["head"], np.zeros(3))


def test_a_latency_is_bridged_by_predicting_the_late_data_to_now():
    sensor = Sensor({"rate": RATE, "noise": 0.0, "latency": 0.05, "dropout": 0.0, "seed": 0})
    estimate = PersonEstimate(0.0)

    def truth(t):
        return moved(WALK * t)

    for k in range(1, 301):  # the controller at 100 Hz
        now = k / 100
        for described, joints in sensor.updates(now, truth):
            assert estimate.update(described, joints) == {}
        if now >= 2.0:
            e = estimate.predict(now)
            newest = np.floor(now * RATE + 1e-9) / RATE - 0.05  # the sample received last
            assert e.age == pytest.approx(now - newest)
            for name in JOINTS:
                np.testing.assert_allclose(e.positions[name], truth(now)[name], atol=1e-6)


def test_bad_input_names_the_field():
    estimate = PersonEstimate()
    with pytest.raises(ScenarioError, match="unknown joint 'knee'"):
        estimate.update(0.0, {"knee": [0, 0, 0]})
    with pytest.raises(ScenarioError, match="joints.head"):
        estimate.update(0.0, {"head": [0.0, np.nan, 0.0]})
    with pytest.raises(ScenarioError, match="joints.neck"):
        estimate.update(0.0, {"neck": [0.0, 1.0]})
    with pytest.raises(ScenarioError, match="noise"):
        PersonEstimate(-0.01)
    with pytest.raises(ScenarioError, match="switch"):
        PersonEstimate(switch=1.5)
    assert estimate.predict(0.0) is None  # nothing was taken in


# -- (d) the sensor ------------------------------------------------------------------------------


def still(t):
    return START


def collect(sensor: Sensor, duration: float, truth=still, dt: float = 0.01):
    updates = []
    for k in range(1, int(round(duration / dt)) + 1):
        for u in sensor.updates(k * dt, truth):
            updates.append((k * dt, *u))
    return updates  # (period end, described time, joints)


def test_the_sensor_delivers_each_sample_in_the_period_it_arrives_describing_the_person_latency_earlier():
    sensor = Sensor({"rate": 25.0, "noise": 0.0, "latency": 0.08, "dropout": 0.0, "seed": 1})
    updates = collect(sensor, 2.0, truth=lambda t: moved(WALK * t))
    assert len(updates) == 51  # k/25 for k = 0 … 50
    for k, (end, described, joints) in enumerate(updates):
        assert described == pytest.approx(k / 25 - 0.08, abs=1e-12)
        assert end - 0.01 - 1e-9 < k / 25 <= end + 1e-9
        for name in JOINTS:
            np.testing.assert_allclose(joints[name], START[name] + WALK * described, atol=1e-12)


def test_the_sensor_s_noise_and_dropout_have_the_asked_statistics():
    sensor = Sensor({"rate": 60.0, "noise": 0.02, "latency": 0.0, "dropout": 0.25, "seed": 7})
    updates = collect(sensor, 100.0)
    assert abs(1 - len(updates) / 6001 - 0.25) < 0.02  # 6001 samples, a quarter lost
    errors = np.array([[joints[name] - START[name] for name in JOINTS] for _, _, joints in updates])
    assert errors.std() == pytest.approx(0.02, rel=0.03)
    assert abs(errors.mean()) < 1e-3
    np.testing.assert_allclose(errors.reshape(-1, 3).std(axis=0), 0.02, rtol=0.03)


def test_the_sensor_is_determined_by_its_seed():
    spec = {"rate": 30.0, "noise": 0.01, "latency": 0.05, "dropout": 0.3, "seed": 11}

    def flat(updates):
        return [(d, [j[name].tolist() for name in JOINTS]) for _, d, j in updates]

    first, again = collect(Sensor(spec), 3.0), collect(Sensor(spec), 3.0)
    assert flat(first) == flat(again)
    assert flat(collect(Sensor({**spec, "seed": 12}), 3.0)) != flat(first)
    # A sample's noise does not depend on the dropout: the delivered samples are the same ones.
    everything = {d: j for d, j in flat(collect(Sensor({**spec, "dropout": 0.0}), 3.0))}
    assert all(everything[d] == j for d, j in flat(first))


def test_a_bad_sensor_section_names_the_key():
    spec = {"rate": 30.0, "noise": 0.01, "latency": 0.05, "dropout": 0.0, "seed": 0}
    for key, value in [("rate", 0.0), ("noise", -1.0), ("latency", float("nan")), ("dropout", 1.0), ("seed", 1.5)]:
        with pytest.raises(ScenarioError, match=f"human.sensor.{key}"):
            Sensor({**spec, key: value})
    with pytest.raises(ScenarioError, match="human.sensor.dropout: missing"):
        Sensor({k: v for k, v in spec.items() if k != "dropout"})
