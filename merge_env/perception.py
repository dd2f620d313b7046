"""Perception: a constant-velocity Kalman filter per target, on the flat observation
(docs/failsafe.md, "Perception"). Shared by every policy.

Per track the state is ``m = [x, y, v_x, v_y]`` (world frame, m and m/s) with covariance ``P``.

* **Predict** (every env step, T = ``dt`` = 0.1 s): ``m <- F m``, ``P <- F P F' + Q`` with
  ``F = [[I, T I], [0, I]]``. The process noise is the paper's: the target's velocity is
  ``W ~ N(W', Q_W)``, white, held over the step, ``Q_W = R diag(sigma_x^2, sigma_y^2) R'``
  (sigma_x^2 = 3, sigma_y^2 = 0.707 m^2/s^2, R the lane heading), so the position gains
  ``Q_W T^2`` per step (eq 20). The *mean* velocity W' itself may change (an IDM target speeds
  up at up to 1.5 m/s^2 or brakes): it random-walks with ``R diag(a_l^2, a_c^2) R' T^2``,
  ``a_l = 1.5 m/s^2`` (IDM's a_max, config/IdmParams), ``a_c = 0.3 m/s^2``.
* **Measure**: each present observation slot gives ``z = [x, y, v_x, v_y]`` (the sensed mean
  velocity) with ``R = diag(p^2, p^2, v^2, v^2)`` from the env's ``SensorConfig``
  (position_noise p, velocity_noise v), floored at 0.02 m and 0.02 m/s (the float32 observation
  and a well-conditioned filter when noise is off).
* **Gate**: a measurement may update a track only if its Mahalanobis distance
  ``d^2 = y' S^-1 y`` (``S = P + R``, H = I) is below the chi-square 99.99 % quantile with
  4 degrees of freedom, 23.51. (At 99.9 %, 18.47, one measurement in a thousand of a
  consistent filter leaves its own gate and starts a ghost track; the env's targets are
  at least 6 m apart in a lane, so the wider gate never confuses two of them.)
* **Associate**: observation slots are sorted by distance every step, so slot k is not a stable
  id. Pairs are taken greedily by smallest ``d^2`` over all gated (track, measurement) pairs
  (global nearest neighbour).
* **Dropouts**: a track without a measurement is predicted only (its covariance grows) and kept
  for ``max_coast`` = 1.5 s of missed steps, then deleted. An unmatched measurement starts a
  track with ``P = R`` (position and velocity are both measured).
* **Duplicates**: a measurement outside its own track's gate (0.01 % of them when the filter
  is consistent) starts a second track on the same target. Two tracks whose difference is within
  the 99 % quantile (13.28) of ``N(0, P_1 + P_2)`` are one target: the one with fewer
  measurements is dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from merge_env.observation import N_TARGET, TARGET_INDEX, TARGETS_START, ObservationLayout
from merge_env.validation import finite

CHI2_4DOF_9999 = 23.513  # chi-square 99.99 % quantile, 4 degrees of freedom (gate)
CHI2_4DOF_99 = 13.277  # chi-square 99 % quantile, 4 degrees of freedom (duplicate tracks)
POSITION_NOISE_FLOOR = 0.02  # [m]
VELOCITY_NOISE_FLOOR = 0.02  # [m/s]
_PRESENT, _X, _Y, _VX, _VY, _HEADING = (TARGET_INDEX[k] for k in
                                        ("present", "x", "y", "vx", "vy", "heading"))


@dataclass(frozen=True)
class TrackerConfig:
    """Constants of :class:`TargetTracker` (module docstring: their sources)."""

    dt: float = 0.1  # [s] env step between updates
    sigma_x2: float = 3.0  # [m^2/s^2] paper's sigma_x^2 (velocity noise along the lane)
    sigma_y2: float = 0.707  # [m^2/s^2] paper's sigma_y^2 (across the lane)
    accel_long: float = 1.5  # [m/s^2] a_l: random walk of the mean velocity along the lane
    accel_lat: float = 0.3  # [m/s^2] a_c: across it
    position_noise: float = 0.0  # [m] the env's SensorConfig.position_noise
    velocity_noise: float = 0.0  # [m/s] the env's SensorConfig.velocity_noise
    gate: float = CHI2_4DOF_9999  # Mahalanobis d^2 threshold
    max_coast: float = 1.5  # [s] a track is kept this long without a measurement

    def __post_init__(self) -> None:
        finite("dt", self.dt, 0.0, 1.0, lo_open=True)
        finite("sigma_x2", self.sigma_x2, 0.0, 100.0)
        finite("sigma_y2", self.sigma_y2, 0.0, 100.0)
        finite("accel_long", self.accel_long, 0.0, 20.0)
        finite("accel_lat", self.accel_lat, 0.0, 20.0)
        finite("position_noise", self.position_noise, 0.0, 10.0)
        finite("velocity_noise", self.velocity_noise, 0.0, 10.0)
        finite("gate", self.gate, 0.0, 1e6, lo_open=True)
        finite("max_coast", self.max_coast, 0.0, 60.0)

    @classmethod
    def from_env(cls, env_config, traffic=None) -> TrackerConfig:
        """The tracker for an env's ``EnvConfig`` (step, sensor noise) and ``TrafficConfig``."""
        sig_x2, sig_y2 = (3.0, 0.707) if traffic is None else (traffic.sigma_x2,
                                                               traffic.sigma_y2)
        sens = env_config.sensors
        return cls(dt=env_config.dt, sigma_x2=sig_x2, sigma_y2=sig_y2,
                   position_noise=sens.position_noise, velocity_noise=sens.velocity_noise)


@dataclass
class Track:
    """One tracked target: estimate ``mean`` [x, y, v_x, v_y], covariance ``cov`` (4x4),
    lane ``heading`` [rad], a stable ``id``, its ``age`` [s] and the time since its last
    measurement ``coast`` [s]."""

    id: int
    mean: np.ndarray
    cov: np.ndarray
    heading: float
    age: float = 0.0
    coast: float = 0.0
    measured: bool = True  # updated by a measurement in the last step
    hits: int = 1  # measurements it has had


def _rotation(heading: float) -> np.ndarray:
    c, s = math.cos(heading), math.sin(heading)
    return np.array([[c, -s], [s, c]])


class TargetTracker:
    """Constant-velocity Kalman filter per target on the flat observation.

    ``reset()`` at every episode start, then ``update(obs)`` once per env step (the first call
    after reset only initialises); ``tracks`` (and ``update``'s return value) are the current
    tracks, ``target_set()`` the verifier's input (merge_env.safety.verifier.TargetSet).
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        cfg = self.config
        p = max(cfg.position_noise, POSITION_NOISE_FLOOR)
        v = max(cfg.velocity_noise, VELOCITY_NOISE_FLOOR)
        self._r = np.diag([p * p, p * p, v * v, v * v])
        dt = cfg.dt
        self._f = np.eye(4)
        self._f[0, 2] = self._f[1, 3] = dt
        self._q_cache: dict[float, np.ndarray] = {}  # Q per lane heading (a few per episode)
        self.tracks: list[Track] = []
        self._next_id = 0
        self._started = False

    def reset(self) -> None:
        self.tracks = []
        self._next_id = 0
        self._started = False

    # ------------------------------------------------------------------ pieces

    def process_noise(self, heading: float) -> np.ndarray:
        """Q of one step for a target on a lane of this heading (module docstring)."""
        q = self._q_cache.get(heading)
        if q is None:
            q = self._q_cache[heading] = self._process_noise(heading)
            q.setflags(write=False)  # shared by every call with this heading
        return q

    def _process_noise(self, heading: float) -> np.ndarray:
        cfg = self.config
        r = _rotation(heading)
        t2 = cfg.dt * cfg.dt
        q = np.zeros((4, 4))
        q[:2, :2] = r @ np.diag([cfg.sigma_x2, cfg.sigma_y2]) @ r.T * t2
        q[2:, 2:] = r @ np.diag([cfg.accel_long ** 2, cfg.accel_lat ** 2]) @ r.T * t2
        return q

    @staticmethod
    def measurements(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The present slots of an observation: z (m, 4) = [x, y, v_x, v_y] and headings."""
        o = np.asarray(obs, dtype=np.float64).reshape(-1)
        try:
            n_slots = ObservationLayout.from_size(o.size).n_slots  # v0's or v1's (with a tail)
        except ValueError as exc:
            raise ValueError(f"obs: size {o.size} does not match the observation layout"
                             ) from exc
        slots = o[TARGETS_START:TARGETS_START + N_TARGET * n_slots].reshape(n_slots, N_TARGET)
        present = slots[slots[:, _PRESENT] > 0.5]
        z = present[:, [_X, _Y, _VX, _VY]].copy()
        return z, present[:, _HEADING].copy()

    def _predict(self) -> None:
        f = self._f
        for tr in self.tracks:
            tr.mean = f @ tr.mean
            tr.cov = f @ tr.cov @ f.T + self.process_noise(tr.heading)
            tr.age += self.config.dt
            tr.coast += self.config.dt
            tr.measured = False

    def _new_track(self, z: np.ndarray, heading: float) -> None:
        self.tracks.append(Track(id=self._next_id, mean=z.copy(), cov=self._r.copy(),
                                 heading=float(heading)))
        self._next_id += 1

    def mahalanobis(self, track: Track, z: np.ndarray) -> float:
        """d^2 of a measurement to a (predicted) track."""
        y = z - track.mean
        return float(y @ np.linalg.solve(track.cov + self._r, y))

    # ------------------------------------------------------------------ API

    def update(self, obs: np.ndarray) -> list[Track]:
        """One env step: predict every track, associate the observation's targets (gated,
        greedy nearest), update, start new tracks, drop tracks coasting beyond max_coast."""
        z_all, headings = self.measurements(obs)
        if not np.all(np.isfinite(z_all)):
            raise ValueError("obs: target slots must be finite")
        if self._started:
            self._predict()
        self._started = True
        n_z = z_all.shape[0]
        pairs = []
        gate = self.config.gate
        if n_z:
            for i, tr in enumerate(self.tracks):
                y = z_all - tr.mean  # every measurement's innovation, one solve for all
                d2 = np.einsum("ij,ji->i", y, np.linalg.solve(tr.cov + self._r, y.T))
                pairs.extend((float(d2[k]), i, k) for k in np.flatnonzero(d2 <= gate))
        pairs.sort()
        used_t, used_z = set(), set()
        for _, i, k in pairs:
            if i in used_t or k in used_z:
                continue
            used_t.add(i)
            used_z.add(k)
            tr = self.tracks[i]
            s = tr.cov + self._r
            gain = np.linalg.solve(s, tr.cov).T  # P S^-1 (S, P symmetric)
            tr.mean = tr.mean + gain @ (z_all[k] - tr.mean)
            i_kh = np.eye(4) - gain
            # Joseph form: stays symmetric positive definite
            tr.cov = i_kh @ tr.cov @ i_kh.T + gain @ self._r @ gain.T
            tr.heading = float(headings[k])
            tr.coast = 0.0
            tr.measured = True
            tr.hits += 1
        for k in range(n_z):
            if k not in used_z:
                self._new_track(z_all[k], headings[k])
        limit = self.config.max_coast + 1e-9
        self.tracks = [tr for tr in self.tracks if tr.coast <= limit]
        self._drop_duplicates()
        return list(self.tracks)

    def _drop_duplicates(self) -> None:
        drop = set()
        for i, a in enumerate(self.tracks):
            for b in self.tracks[i + 1:]:
                if a.id in drop or b.id in drop:
                    continue
                d = a.mean - b.mean
                m = a.cov + b.cov
                if float(d @ d) >= CHI2_4DOF_99 * float(np.trace(m)):
                    continue  # d^T M^-1 d >= |d|^2 / trace(M): not a duplicate
                if float(d @ np.linalg.solve(m, d)) < CHI2_4DOF_99:
                    drop.add(b.id if (b.hits, -b.id) < (a.hits, -a.id) else a.id)
        if drop:
            self.tracks = [tr for tr in self.tracks if tr.id not in drop]

    def target_set(self):
        """The current tracks as the fail-safe verifier's ``TargetSet`` (estimates and
        covariances at the time of the last update)."""
        from merge_env.safety.verifier import TargetSet

        if not self.tracks:
            return TargetSet.empty()
        return TargetSet.from_arrays(np.array([t.mean for t in self.tracks]),
                                     np.array([t.cov for t in self.tracks]),
                                     np.array([t.heading for t in self.tracks]))
