"""The estimate of the person: a filter between the tracker's noisy, late and gappy joint
positions and the controller (docs/method.md §10.2).

Each joint, each axis, follows a constant-velocity model. Two Kalman filters share it, a
steady one and a manoeuvring one, and an interacting multiple model (IMM, Bar-Shalom) mixes
them, with the mode probabilities shared by the three axes of a joint: quiet at rest, quick
when the person starts moving. The state of every joint lives in arrays over
:data:`solver.person.JOINTS`, so an update and a prediction cost a few numpy operations
whatever the number of joints.

A measurement farther from its joint's prediction than a person can move (plus the tracker's
noise) is refused (``jump``); a joint refused :data:`REACQUIRE_AFTER` times in a row at one
consistent new place restarts there (``reacquired``); data not newer than the newest update
taken in is refused (``out_of_order``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from solver.errors import ScenarioError
from solver.person import JOINTS, RADII, Body
from solver.terms.base import Human

REASONS = ("jump", "out_of_order", "reacquired")
# The person may be this many σ of the least known joint from the estimate: what speed and
# separation monitoring adds to Z (a 3D Gaussian lies beyond 2σ in one axis about once in 20).
UNCERTAINTY_SIGMAS = 2.0
# The acceleration [m/s²] by which a person's joint may leave its constant-velocity prediction:
# a hand starting a reach (0 to 3 m/s within 0.3 s); over a 30 Hz tracker's 50 ms latency and
# 33 ms between frames it adds 3.5 cm.
PERSON_ACCELERATION = 10.0
# The steady model's process noise [m²/s³]: a standing person's joints sway by millimetres.
STEADY_Q = 0.01
# The manoeuvring model's [m²/s³]: a joint going from rest to walking pace within a frame or two.
MANOEUVRE_Q = 1000.0
# The probability of a switch between the two models per update (Markov chain): 0.001 keeps a
# standing person quiet under 3 cm of noise (at 0.01 single noise draws read up to 5 m/s) and
# still reads a walk within 5 % 0.3 s after it starts.
SWITCH = 0.001
# How fast the gate lets a joint leave its constant-velocity prediction [m/s]: the reach of a
# measurement is MAX_JOINT_SPEED·Δt (plus the noise), Δt since the joint's newest accepted data.
# The prediction already carries the joint's estimated velocity, so this bounds how much the
# velocity may change within Δt. A punch takes the wrist to 5–8 m/s in about a tenth of a second,
# some 2 m/s within one 30 Hz frame; 5 m/s within a frame (150 m/s²) is beyond a person, while a
# tracker's mistakes (left and right swapped, a joint put on someone else) jump by decimetres to a
# metre at once: at 30 Hz the reach is 0.17 m. A 10 m/s punch passes at 15, 30 and 60 Hz.
MAX_JOINT_SPEED = 5.0
# The gate's allowance for noise, in σ of the innovation (a 3D Gaussian lies beyond 4σ once in 900).
GATE_SIGMAS = 4.0
# Consecutive refusals at one consistent place after which the joint restarts there.
REACQUIRE_AFTER = 3
# The velocity uncertainty of a joint that starts or restarts [m/s]: brisk walking pace.
START_SPEED_SIGMA = 2.0
# The tracker's noise is floored at this [m]: a positive R keeps the likelihoods bounded.
NOISE_FLOOR = 0.002
# The covariance entries pp, pv, vv as products of the (p, v) rows: spread[_FIRST] · spread[_SECOND].
_FIRST, _SECOND = [0, 0, 1], [0, 1, 1]


@dataclass(frozen=True)
class Estimate:
    """The person as the filter sees them at one time.

    Attributes:
        positions: joint → (3,) position [m], predicted to the asked time.
        velocities: joint → (3,) velocity [m/s].
        sigma: joint → 1-σ uncertainty [m] of the filtered position at the joint's newest data,
            the axis least known (what the prediction adds over the data's age is
            :attr:`uncertainty`'s term).
        age: from the newest accepted data to the asked time [s].
        ages: joint → from that joint's newest accepted data to the asked time [s].
    """

    positions: dict[str, np.ndarray]
    velocities: dict[str, np.ndarray]
    sigma: dict[str, float]
    age: float
    ages: dict[str, float]

    @property
    def velocity(self) -> np.ndarray:
        """The person's velocity as one vector: the mean of the joints' velocities [m/s], (3,)."""
        return np.mean(list(self.velocities.values()), axis=0)

    @property
    def uncertainty(self) -> float:
        """How far the person may be from the estimate [m]: UNCERTAINTY_SIGMAS σ of the joint least
        known, plus how far a person accelerating at PERSON_ACCELERATION leaves a constant-velocity
        prediction over the data's age, ½·a·age²; what speed and separation monitoring adds to Z
        (docs/method.md §10.2)."""
        return max(self.joint_uncertainty(name) for name in self.sigma)

    def joint_uncertainty(self, name: str) -> float:
        """How far joint ``name`` may be from its estimate [m] (see :attr:`uncertainty`)."""
        drift = 0.5 * PERSON_ACCELERATION * max(self.ages[name], 0.0) ** 2
        return UNCERTAINTY_SIGMAS * self.sigma[name] + drift

    def human(self, eye: np.ndarray, gaze: np.ndarray, radii: dict[str, float] | None, head=None) -> Human:
        """The person the controller sees: the estimated body (joints and their velocities) with
        ``radii`` [m] (absent: the defaults), the eyes ``eye`` [m] carried from where the data put
        the head (``head`` [m], when the data had one) to where the estimate has it, looking along
        ``gaze``, and the estimate's :attr:`uncertainty`."""
        if head is not None and "head" in self.positions:
            eye = np.asarray(eye, float) + self.positions["head"] - np.asarray(head, float)
        body = Body(dict(self.positions), {**RADII, **(radii or {})}, dict(self.velocities))
        return Human(np.asarray(eye, float), np.asarray(gaze, float), body, uncertainty=self.uncertainty)

    def as_dict(self) -> dict:
        """The estimate as JSON-friendly lists: ``positions``, ``velocities`` (joint → [x, y, z]),
        ``sigma`` (joint → [m]), ``age`` [s], ``velocity`` (the mean joint velocity [m/s]) and
        ``speed`` (its norm [m/s])."""
        velocity = self.velocity
        return {
            "positions": {name: p.tolist() for name, p in self.positions.items()},
            "velocities": {name: v.tolist() for name, v in self.velocities.items()},
            "sigma": dict(self.sigma),
            "age": self.age,
            "velocity": velocity.tolist(),
            "speed": float(np.linalg.norm(velocity)),
        }


def _positive(field: str, value: float, unit: str, zero: bool = False) -> float:
    """``value`` as a float > 0 (≥ 0 with ``zero``), or a ScenarioError naming ``field``."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ScenarioError(field, f"must be a number {unit} (got {value!r})") from None
    if not math.isfinite(value) or value < 0 or (value == 0 and not zero):
        raise ScenarioError(field, f"must be a finite number {'≥' if zero else '>'} 0 {unit} (got {value})")
    return value


class PersonEstimate:
    """An IMM of two constant-velocity Kalman filters per joint and axis, with outlier gating.

    Per axis the state is ``x = [p, v]``; over an interval ``T`` it moves by
    ``F = [[1, T], [0, 1]]`` with the continuous white-noise-acceleration process noise
    ``Q = q·[[T³/3, T²/2], [T²/2, T]]``, ``q`` the model's; the tracker measures ``p`` with
    variance ``R = noise²``.

    Args:
        noise: the tracker's σ per coordinate [m], floored at :data:`NOISE_FLOOR`.
        steady_q: the steady model's process noise [m²/s³].
        manoeuvre_q: the manoeuvring model's [m²/s³].
        switch: the probability of a switch between the models per update.
        max_joint_speed: the largest velocity change the gate believes within one interval [m/s].
        gate_sigmas: the gate's allowance for noise, in σ of the innovation.
        reacquire_after: consecutive refusals at one place after which a joint restarts there.
        start_speed_sigma: the velocity uncertainty of a joint that (re)starts [m/s].

    Attributes:
        rejected: reason (one of :data:`REASONS`) → number of joint measurements since the last
            reset.
    """

    def __init__(
        self,
        noise: float = 0.01,
        *,
        steady_q: float = STEADY_Q,
        manoeuvre_q: float = MANOEUVRE_Q,
        switch: float = SWITCH,
        max_joint_speed: float = MAX_JOINT_SPEED,
        gate_sigmas: float = GATE_SIGMAS,
        reacquire_after: int = REACQUIRE_AFTER,
        start_speed_sigma: float = START_SPEED_SIGMA,
    ):
        noise = _positive("noise", noise, "[m]", zero=True)
        self.noise = max(noise, NOISE_FLOOR)
        self.q = np.array(
            [_positive("steady_q", steady_q, "[m²/s³]"), _positive("manoeuvre_q", manoeuvre_q, "[m²/s³]")]
        )
        switch = float(switch)
        if not 0 <= switch < 1:
            raise ScenarioError("switch", f"must be a probability in [0, 1) (got {switch})")
        self.transition = np.array([[1 - switch, switch], [switch, 1 - switch]])  # [from, to]
        self.max_joint_speed = _positive("max_joint_speed", max_joint_speed, "[m/s]")
        self.gate_sigmas = _positive("gate_sigmas", gate_sigmas, "[σ]", zero=True)
        if int(reacquire_after) != reacquire_after or reacquire_after < 1:
            raise ScenarioError("reacquire_after", f"must be an integer ≥ 1 (got {reacquire_after})")
        self.reacquire_after = int(reacquire_after)
        self.start_speed_sigma = _positive("start_speed_sigma", start_speed_sigma, "[m/s]")
        self._index = {name: i for i, name in enumerate(JOINTS)}
        self.reset()

    def reset(self) -> None:
        """Forgets every joint and the refusal counts."""
        n, m = len(JOINTS), len(self.q)
        # Per joint and model, per axis: position [m], velocity [m/s] and the covariance's
        # entries pp [m²], pv [m²/s], vv [m²/s²]: (J, M, 5, 3).
        self._x = np.zeros((n, m, 5, 3))
        self._mu = np.full((n, m), 1.0 / m)  # mode probabilities, shared by the axes
        # The models' mixture, what a prediction starts from: (J, 5, 3), rows as above, and
        # its process noise Σ μ_i q_i [m²/s³].
        self._c = np.zeros((n, 5, 3))
        self._cq = np.zeros(n)
        self._t = np.full(n, -np.inf)  # each joint's newest accepted data [s]
        self._known = np.zeros(n, bool)
        self._known_index = np.zeros(0, int)
        self._known_names: tuple[str, ...] = ()
        self._latest = -np.inf  # the newest accepted data of any joint [s]
        # The place of consecutive refusals: its newest measurement, its time and their number.
        self._far_p = np.zeros((n, 3))
        self._far_t = np.zeros(n)
        self._far_count = np.zeros(n, int)
        self._newest = -np.inf  # the newest update taken in [s]
        self.rejected = dict.fromkeys(REASONS, 0)

    def update(self, t: float, joints: Mapping[str, object]) -> dict[str, str]:
        """Takes one tracker update in.

        Args:
            t: the time the data describes [s] (the time received less the tracker's latency).
            joints: joint name (of :data:`solver.person.JOINTS`) → (3,) position [m]; a joint
                absent is not updated (it is predicted).

        Returns:
            joint → reason (of :data:`REASONS`) for every joint not filtered as usual: refused
            (``jump``; ``out_of_order``, every joint of an update whose ``t`` is not after the
            newest update taken in) or restarted at its measurement (``reacquired``).

        Raises:
            ScenarioError: for an unknown joint or a position that is not 3 finite numbers.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ScenarioError("t", f"must be a finite time [s] (got {t})")
        index, z = self._measurements(joints)
        if not len(index):
            return {}
        if t <= self._newest:
            self.rejected["out_of_order"] += len(index)
            return dict.fromkeys(joints, "out_of_order")
        self._newest = t
        reasons: dict[str, str] = {}
        new = ~self._known[index]
        self._start(index[new], z[new])
        dt = np.where(new, 0.0, t - self._t[index])  # [s]; a new joint was started at its data
        accepted = new | self._gate(index, dt, z)
        self._far_count[index[accepted]] = 0
        far = ~accepted
        if far.any():
            back = self._refuse(index[far], t, z[far])
            self._start(index[far][back], z[far][back])
            for i, b in zip(index[far], back):
                reason = "reacquired" if b else "jump"
                reasons[JOINTS[i]] = reason
                self.rejected[reason] += 1
            accepted[far] = back
        filtered = accepted & ~new & ~far
        self._filter(index[filtered], dt[filtered], z[filtered])
        self._t[index[accepted]] = t
        if accepted.any():
            self._latest = t
        self._known_index = np.flatnonzero(self._known)
        self._known_names = tuple(JOINTS[i] for i in self._known_index)
        return reasons

    def predict(self, t: float) -> Estimate | None:
        """The person at time ``t`` [s], each joint moved on at its velocity from its newest data.

        Returns:
            None before any data.
        """
        k = self._known_index
        if not len(k):
            return None
        c = self._c[k]  # (K, 5, 3)
        dt = t - self._t[k]  # (K,) [s]
        d = dt[:, None]
        positions = c[:, 0] + d * c[:, 1]  # (K, 3) [m]
        # The filtered position's variance at the joint's newest data, per axis [m²]. Neither the
        # prediction's F P Fᵀ nor Q is added: the mixture's velocity variance while the manoeuvring
        # model weighs in (σ ≈ 2 m/s: a device for noticing a change, not a person's motion) would
        # put a walking person's wrist half a metre from its prediction 80 ms on. What a person's
        # acceleration adds over the data's age is Estimate.uncertainty's own term.
        variance = c[:, 2]
        names = self._known_names
        return Estimate(
            dict(zip(names, positions)),
            dict(zip(names, c[:, 1])),
            dict(zip(names, np.sqrt(variance.max(axis=1)).tolist())),
            float(t) - self._latest,
            dict(zip(names, dt.tolist())),
        )

    # -- the steps of an update -----------------------------------------------------------------

    def _measurements(self, joints: Mapping[str, object]) -> tuple[np.ndarray, np.ndarray]:
        """The (N,) joint indices and (N, 3) positions [m] of an update, checked."""
        try:
            index = np.array([self._index[name] for name in joints], int)
        except KeyError as error:
            raise ScenarioError("joints", f"unknown joint {error.args[0]!r}; joints: {', '.join(JOINTS)}") from None
        try:
            z = np.array(list(joints.values()), float)
        except (TypeError, ValueError):
            z = np.empty(0)
        if z.shape != (len(index), 3) or not np.isfinite(z).all():
            for name, position in joints.items():
                try:
                    p = np.asarray(position, float)
                except (TypeError, ValueError):
                    p = np.empty(0)
                if p.shape != (3,) or not np.isfinite(p).all():
                    raise ScenarioError(f"joints.{name}", f"must be 3 finite coordinates [m] (got {position!r})")
        return index, z

    def _start(self, index: np.ndarray, z: np.ndarray) -> None:
        """Starts joints at their measurements ``z`` [m], at rest with :attr:`start_speed_sigma`."""
        if not len(index):
            return
        x = np.zeros((len(index), len(self.q), 5, 3))
        x[:, :, 0] = z[:, None]
        x[:, :, 2] = self.noise**2
        x[:, :, 4] = self.start_speed_sigma**2
        self._x[index] = x
        self._mu[index] = 1.0 / len(self.q)
        self._far_count[index] = 0
        self._known[index] = True
        self._combine(index)

    def _gate(self, index: np.ndarray, dt: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Which measurements ``z`` [m] lie within reach of their joint's prediction ``dt`` [s]
        on: ``‖z − p̂‖ ≤ max_joint_speed·Δt + gate_sigmas·σ_ν``, with ``σ_ν²`` the largest axis of
        ``F P Fᵀ + R`` (what the process noise would add, the reach bounds)."""
        c, d = self._c[index], dt[:, None]
        miss = np.linalg.norm(z - c[:, 0] - d * c[:, 1], axis=1)
        variance = c[:, 2] + d * (2 * c[:, 3] + d * c[:, 4]) + self.noise**2
        return miss <= self.max_joint_speed * dt + self.gate_sigmas * np.sqrt(variance.max(axis=1))

    def _refuse(self, index: np.ndarray, t: float, z: np.ndarray) -> np.ndarray:
        """Counts refusals at one consistent place (each within reach of the previous refused
        measurement); True where a joint has had :attr:`reacquire_after` of them in a row."""
        reach = self.max_joint_speed * (t - self._far_t[index]) + self.gate_sigmas * math.sqrt(2) * self.noise
        same = (self._far_count[index] > 0) & (np.linalg.norm(z - self._far_p[index], axis=1) <= reach)
        self._far_count[index] = np.where(same, self._far_count[index] + 1, 1)
        self._far_p[index], self._far_t[index] = z, t
        return self._far_count[index] >= self.reacquire_after

    def _filter(self, index: np.ndarray, dt: np.ndarray, z: np.ndarray) -> None:
        """One IMM cycle (mixing, each model's Kalman step, mode probabilities, mixture) for the
        joints ``index``, each ``dt`` [s] after its previous data, measured at ``z`` [m]."""
        if not len(index):
            return
        x = self._x[index]  # (N, M, 5, 3)
        # Mixing: w[n, i, j] = P(model i before | model j now); c[n, j] the predicted mode probabilities.
        joint = self._mu[index][:, :, None] * self.transition  # (N, M, M)
        c = joint.sum(axis=1)
        w = joint / c[:, None, :]
        mean = np.einsum("nij,nira->njra", w, x[:, :, :2])  # (N, M, 2, 3)
        spread = x[:, :, None, :2] - mean[:, None]  # (N, M_i, M_j, 2, 3)
        cov = np.einsum("nij,nira->njra", w, x[:, :, 2:]) + np.einsum(
            "nij,nijra->njra", w, spread[:, :, :, _FIRST] * spread[:, :, :, _SECOND]
        )  # (N, M, 3, 3): pp, pv, vv
        p, v = mean[:, :, 0], mean[:, :, 1]
        pp, pv, vv = cov[:, :, 0], cov[:, :, 1], cov[:, :, 2]
        # Prediction: F P Fᵀ + Q(T) per model.
        T = dt[:, None, None]
        q = self.q[None, :, None]
        p = p + T * v
        pp = pp + T * (2 * pv + T * vv) + q * T**3 / 3
        pv = pv + T * vv + q * T**2 / 2
        vv = vv + q * T
        # Kalman step with H = [1, 0]: the innovation, its variance S = pp + R and the gains.
        innovation = z[:, None, :] - p  # (N, M, 3)
        s = pp + self.noise**2
        gain_p, gain_v = pp / s, pv / s
        self._x[index] = np.stack(
            (p + gain_p * innovation, v + gain_v * innovation, pp - gain_p * pp, pv - gain_p * pv, vv - gain_v * pv),
            axis=2,
        )
        # Mode probabilities: c times the likelihood of the innovation over the three axes.
        log_mu = np.log(c) - 0.5 * (innovation**2 / s + np.log(2 * np.pi * s)).sum(axis=2)  # (N, M)
        mu = np.exp(log_mu - log_mu.max(axis=1, keepdims=True))
        self._mu[index] = mu / mu.sum(axis=1, keepdims=True)
        self._combine(index)

    def _combine(self, index: np.ndarray) -> None:
        """The models' mixture as one mean and covariance per joint and axis (moment matching)."""
        x, mu = self._x[index], self._mu[index]
        mean = np.einsum("nm,nmra->nra", mu, x[:, :, :2])  # (N, 2, 3)
        spread = x[:, :, :2] - mean[:, None]  # (N, M, 2, 3)
        cov = np.einsum("nm,nmra->nra", mu, x[:, :, 2:] + spread[:, :, _FIRST] * spread[:, :, _SECOND])
        self._c[index] = np.concatenate((mean, cov), axis=1)
        self._cq[index] = mu @ self.q
