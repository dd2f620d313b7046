"""RightTurn-v0, -v1 and -v2: the Huang & Panagou (ACC 2017) right-turn and merge as a
Gymnasium env.

v0 is the paper's model; v1 the same world with saturating tyres and actuator limits
(docs/model.md §8); v2 v1's physics with a 150 m sight line and targets that brake within
friction (docs/world-v2.md).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from merge_env import geometry as geo
from merge_env import metrics as met
from merge_env.actions import ActionMap
from merge_env.config import (
    ENV_VERSIONS,
    EnvConfig,
    Scenario,
    default_vehicle,
    load_env_config,
    load_scenario,
)
from merge_env.dynamics import (
    N_STATE,
    P_MU,
    VR_A_LAT,
    VR_A_LON,
    VR_UTIL_F,
    VR_UTIL_R,
    VR_YAW_ACC,
    G,
    integrate_actuated,
    integrator_code,
    vehicle_report,
)
from merge_env.observation import (
    FORCE_FIELD_BOUND,
    WORLD_LAYOUT,
    ObservationLayout,
    build_observation,
    observation_table,
    observation_tail,
    sense_friction,
    sense_targets,
)
from merge_env.reward import reward_terms, speed_target
from merge_env.traffic import (
    BEHAVIOURS,
    N_TARGET_COLS,
    T_HEADING,
    T_V0,
    T_VMEAN,
    T_WX,
    T_X,
    T_Y,
    traffic_step,
)


class RightTurnEnv(gym.Env):
    """
    ## Description

    An ego car on road ζ (travelling north along x = 0) turns right through a quarter-ellipse
    arc from C1 = (0, 0) to C2 = (9, 7) and merges into road γ (y = 7, travelling east), where
    target cars drive through the intersection from far upstream. The ego is the nonlinear
    dynamic bicycle of Huang & Panagou (ACC 2017), eqs (2)–(7), with the CLS 63 AMG
    parameters, integrated in 0.005 s substeps (RK4 by default; Euler, the paper's eq (9),
    selectable). Targets keep their lane and follow the paper's Gaussian velocity model,
    seeded from ``reset(seed=...)``. One step is 0.1 s (10 Hz). See docs/model.md.

    Three worlds share this class (``version``; one registered id each):

    * ``merge_env/RightTurn-v0``: the paper's model exactly (linear tyres without a friction
      limit, instantaneous actuators, the paper's input bounds). For reproduction.
    * ``merge_env/RightTurn-v1``: the benchmark. The same geometry, traffic and metrics, and
      v0's observation plus the applied actuator state and a friction estimate, with Fiala
      brush tyres (the paper's cornering stiffness at zero slip, friction μ = 1, static axle
      loads, friction ellipse), braking on both axles (65 % front),
      driving on the front axle, and actuator limits: |δ_f| ≤ 0.6 rad, |δ̇_f| ≤ 0.6 rad/s and
      |Ḟ_l| ≤ 55.5 kN/s, applied every 0.005 s substep (docs/dynamics.md). The paper's
      35 m sight line.
    * ``merge_env/RightTurn-v2``: the benchmark, the default of every tool. v1's physics and
      observation fields, seen to 150 m (AASHTO's intersection sight distance for a right
      turn from a stop is 97.5 m at 15 m/s) with 8 target slots, so every target of the
      shipped scenarios within the radius is observed; targets brake within friction: the
      driven speed changes by at most μ g per second and the IDM brakes at most
      min(``max_decel``, μ g), μ the episode's road (docs/world-v2.md).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, mapped linearly onto the car's command bounds by
    :class:`merge_env.actions.ActionMap`. v0:

    {action_table_v0}

    v1:

    {action_table_v1}

    ``F_l`` is the longitudinal force per tyre-equivalent (the total is 2 F_l): on v0 all of it
    acts on the front tyres (the paper's F_lf); on v1 driving acts on the front tyres and
    braking is split 65/35 front/rear, and each tyre transmits at most μ F_z. On v1 the
    commanded values are the actuators' targets; they move towards them within their rate
    limits, and ``info["input"]`` reports the applied values. Values outside [-1, 1] act
    exactly like the bound they exceed (``info["input_clipped"]``); NaN or inf raises
    ``ValueError``.

    ## Observation Space

    ``Box(float32)`` of size ``6 + 8 + 8 · n_target_slots`` on v0 (62 with the default 6
    slots) and ``6 + 8 + 8 · n_target_slots + 3`` on v1 (65): v1 appends the applied actuator
    state and a road-friction estimate after the target slots, v0 keeps the paper's
    observation. Every index before the slots' end means the same in both. v1, with 6 slots
    (v0 is the same without the last three rows):

    {observation_table}

    v2 has the same fields with 8 slots (81 entries). Target slots hold the targets inside the
    sensing radius (35 m on v0 and v1, 150 m on v2), nearest first (by distance from the ego's
    centre); empty slots, after the filled ones, are all zeros. Target velocity is the
    tracker's estimate of the target's mean velocity W′ (lane-aligned), heading the lane
    tangent. ``actuator.force`` and ``actuator.steer`` (v1)
    are the applied F_l and δ_f after the actuators' rate limits, as ``info["input"]`` reports
    them (the command is not the state); ``friction.mu_hat`` is the episode's μ as the ego
    estimates it. ``merge_env.decode_observation`` names the fields
    (``merge_env.observation.ObservationLayout`` indexes them).
    Options (``EnvConfig.sensors``, default off): Gaussian noise on the sensed target position
    and velocity (the heading is then that of the noisy velocity) and random detection
    dropouts; they change what the ego senses, never the simulator state. On v1,
    ``mu_noise`` (std, per step) and ``mu_bias`` (relative) make μ̂ = μ (1 + bias) + noise.

    ## Rewards

    The sum of the named terms of ``info["reward_terms"]``: ``progress`` (+ per metre along the
    route), ``speed``, ``lateral``, ``comfort``, ``safety`` (1 − min η when below 1),
    ``effort``, ``time``, the rule terms ``overspeed``, ``accel_bounds`` (nuPlan's comfort
    box), ``tyre`` (utilisation near 1) and ``jerk`` (weight 0 by default), and the one-off
    ``collision``, ``offroad`` and ``success``. Weights are ``EnvConfig.reward``
    (docs/reward.md).

    ## Starting State

    From the scenario (``configs/scenarios``): ``paper-1``, ``paper-2``, ``paper-1-empty`` fix
    the paper's initial conditions (ego at (0.3, −15.5), 9.3 m/s); ``random`` draws the ego's
    start (x ∈ [−0.3, 0.3] m, y ∈ [−25, −10] m, v_l ∈ [6, 12] m/s) and a stream of 8 targets
    (gaps 12–70 m, speeds 10–15 m/s) from the seed.

    ## Episode End

    Terminated on a collision (the two rectangles overlap), on leaving the road
    (|lateral offset| > 1.5 m + ``offroad_margin``), or on success (on road γ with
    x ≥ ``x_goal`` = 45 m inside the lane). Truncated at the scenario's ``time_limit``.

    ## Info

    ``collision``, ``offroad``, ``success``, ``eta`` (per target), ``min_eta``,
    ``collision_probability``, ``ttc`` [s] (inf if none within 10 s), ``lateral_offset`` [m],
    ``lateral_accel`` [m/s²] (ω·|v|, the paper's a_c), ``speed`` [m/s], ``region``,
    ``input_clipped``, ``input`` (F_l [N], δ_f [rad] applied after the actuator limits),
    ``targets_ahead``, ``time`` [s], ``route_s`` [m], ``reward_terms``; from the tyre forces:
    ``accel_lon``, ``accel_lat`` [m/s², body frame], ``yaw_accel`` [rad/s²],
    ``tyre_utilisation`` (front, rear: combined tyre force / (μ F_z); above 1 only on v0's
    linear tyres) and ``mu``, this episode's friction coefficient.

    ## Arguments

    ``gym.make("merge_env/RightTurn-v1", scenario="paper-1", render_mode=None,
    env_config=None)``: ``scenario`` is a name, a YAML path, a mapping or a ``Scenario``;
    ``env_config`` an ``EnvConfig``, mapping or YAML path (a mapping's ``vehicle:`` overrides
    fields of the id's defaults, see ``merge_env.config.load_env_config``); ``version`` (0, 1
    or 2) is set by the registered id. ``reset(options={"scenario": ...})`` switches scenario.
    Friction: a scenario's ``mu`` (e.g. ``random-wet``, μ = 0.5) wins over
    ``EnvConfig.mu_range`` (μ ~ U(range) per episode, from the seeded generator), which wins
    over ``vehicle.mu``.

    ## Version History

    * v0: initial release, the paper's model.
    * v1: saturating Fiala tyres with a friction ellipse and μ, braking on both axles,
      road-wheel steering ±0.6 rad at ≤ 0.6 rad/s, force rate limit; options for sensor noise,
      dropouts and per-episode μ. Same metrics and info keys as v0.
    * v1, observation change (issue 20): the observation gains ``actuator.force``,
      ``actuator.steer`` (the applied actuator state) and ``friction.mu_hat`` (with the
      ``sensors.mu_noise`` / ``mu_bias`` options, off by default) after the target slots, so
      v1 observations grow by 3 entries (62 → 65 with 6 slots); the earlier entries are
      unchanged. ``merge_env.observation.legacy_observation`` drops the new fields for a
      consumer of the earlier layout (the v1 RL agents trained before the change). v0's
      observation is unchanged.
    * v2: v1's physics, car, actuators, metrics and observation fields, with a 150 m sensing
      radius (v1: 35 m, shorter than the ≈ 70 m stopping sight distance at 15 m/s; from it
      no merge could be proven safe against traffic that does not brake), 8 target slots
      (81 entries; every target of ``random`` fits) and targets that brake within friction
      (v1's IDM braked at up to 12.6 m/s², beyond any tyre). The paper's safe region (η)
      uses the same min(``max_decel``, μ g) as the targets' braking. v0 and v1 are unchanged,
      episode for episode (tests/test_env_v2.py). ``merge_env.observation.legacy_observation``
      shows a v2 observation to a v1 agent through its own 6 slots and 35 m.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Scenario | dict = "paper-1",
        render_mode: str | None = None,
        env_config: EnvConfig | dict | str | None = None,
        version: int = 0,
    ) -> None:
        super().__init__()
        if version not in ENV_VERSIONS:
            raise ValueError(f"version must be one of {list(ENV_VERSIONS)}, got {version!r}")
        self.version = version
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}")
        self.render_mode = render_mode
        self.config = load_env_config(env_config, version)
        self.scenario = load_scenario(scenario)
        cfg = self.config
        veh = cfg.vehicle
        self._base_params = veh.as_array()
        self._params = self._base_params.copy()  # this episode's (mu may be drawn per episode)
        self.action_map = ActionMap.from_vehicle(veh)
        self._applied = np.zeros(2)  # actuator state: the applied [F_l, delta_f]
        self._option_rng = np.random.default_rng(0)  # replaced at every reset
        self._mu_rng = np.random.default_rng(0)  # mu_hat's noise; replaced at every reset
        self._method = integrator_code(cfg.integrator)
        self._n_sub = cfg.substeps_per_step
        self.observation_layout = ObservationLayout(cfg.n_target_slots, WORLD_LAYOUT[version])
        if self.observation_layout.tail_fields():  # v1 observes the applied force
            for name in ("force_min", "force_max"):
                value = getattr(veh, name)
                if abs(value) > FORCE_FIELD_BOUND:
                    raise ValueError(
                        f"env_config.vehicle.{name} must be within ±{FORCE_FIELD_BOUND:g} N on "
                        f"RightTurn-v{version} (the observation's actuator.force field), got "
                        f"{value!r}")
        self._obs_low, self._obs_high = self.observation_layout.bounds()
        self._has_tail = bool(self.observation_layout.tail_fields())
        self._no_tail = np.zeros(0)
        self._tail = np.zeros(len(self.observation_layout.tail_fields()))  # its buffer
        self._s_goal = cfg.s_goal
        # v_cap at the turn's entry C1 (eq. 17 at k_c = k(t = 0)): the reward's preview target.
        self._v_cap_entry = float(geo.entry_v_cap(cfg.comfort_accel, cfg.speed_limit))
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(self._obs_low, self._obs_high, dtype=np.float32)
        self._ego = np.zeros(N_STATE)
        self._targets = np.zeros((0, N_TARGET_COLS))
        self._time = 0.0
        self._steps = 0
        self._route_s = 0.0
        self._accel_lon = 0.0  # [m/s^2] previous step's, for the reward's jerk
        self._renderer = None
        self.overlay: dict[str, np.ndarray] = {}  # extra paths to draw (e.g. an MPC plan)
        self._was_reset = False
        self._configure_scenario()

    # ------------------------------------------------------------------ scenario

    def _configure_scenario(self) -> None:
        sc, cfg = self.scenario, self.config
        tr = sc.traffic
        self._behaviour = BEHAVIOURS[tr.behaviour]
        self._sigma = (math.sqrt(tr.sigma_x2), math.sqrt(tr.sigma_y2))
        i = tr.idm
        self._idm = np.array([i.a_max, i.b_comf, i.headway, i.s0, i.delta, tr.max_decel])
        self._speed_rate = math.inf  # set per episode by _limit_targets (its mu)
        mp = np.zeros(met.N_METRIC_PARAMS)
        mp[met.M_EGO_L], mp[met.M_EGO_W] = cfg.vehicle.half_length, cfg.vehicle.half_width
        mp[met.M_T_L], mp[met.M_T_W] = tr.half_length, tr.half_width
        mp[met.M_TR], mp[met.M_DBC] = cfg.reaction_time, cfg.lateral_braking_space
        mp[met.M_A_EGO], mp[met.M_A_T] = cfg.vehicle.max_decel, tr.max_decel
        mp[met.M_SX2], mp[met.M_SY2] = tr.sigma_x2, tr.sigma_y2
        mp[met.M_DT], mp[met.M_NPRED] = cfg.dt, cfg.prediction_samples
        mp[met.M_TTC_H] = cfg.ttc_horizon
        self._metric_params = mp
        self._max_steps = int(round(sc.time_limit / cfg.dt))

    def _initial_targets(self) -> np.ndarray:
        sc, rng = self.scenario, self.np_random
        specs = [(t.x, t.speed) for t in sc.targets]
        rt = sc.random_traffic
        if rt is not None and rt.count > 0:
            x = rng.uniform(*rt.first_x)
            for _ in range(rt.count):
                specs.append((x, rng.uniform(*rt.speed)))
                x -= rng.uniform(*rt.gap)
        targets = np.zeros((len(specs), N_TARGET_COLS))
        for j, (x, v) in enumerate(specs):
            targets[j, T_X], targets[j, T_Y], targets[j, T_HEADING] = x, geo.GAMMA_Y, 0.0
            targets[j, T_VMEAN] = targets[j, T_V0] = targets[j, T_WX] = v
        return targets

    def _initial_ego(self) -> np.ndarray:
        e = self.scenario.ego
        x, y, v_l = e.x, e.y, e.v_l
        if e.randomize is not None:
            r, rng = e.randomize, self.np_random
            x, y, v_l = rng.uniform(*r.x), rng.uniform(*r.y), rng.uniform(*r.v_l)
        return np.array([v_l, e.v_c, 0.0, x, y, 0.5 * math.pi])

    # ------------------------------------------------------------------ gym API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"scenario"}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)} "
                             "(allowed: ['scenario'])")
        if "scenario" in options:
            self.scenario = load_scenario(options["scenario"])
            self._configure_scenario()
        self._ego = self._initial_ego()
        self._was_reset = True
        self._targets = self._initial_targets()
        if self.config.sensors.active or self.config.mu_range is not None:
            self._option_rng = self._spawn_option_rng()
        if self.config.sensors.mu_noise > 0:
            self._mu_rng = self._spawn_option_rng()  # the next child: a stream of its own
        self._params = self._base_params.copy()
        self._params[P_MU] = self._episode_mu()
        self._limit_targets()
        self._applied = np.zeros(2)
        self._time, self._steps = 0.0, 0
        self.overlay = {}
        m = self._metrics()
        self._route_s = m["route_s"]
        obs = self._observation(m["_route"])
        info = self._info(m, self._applied, False, {}, False, False, False)
        self._accel_lon = info["accel_lon"]  # the reward's jerk is its step difference
        if self.render_mode == "human":
            self.render()
        return obs, info

    def set_overlay(self, paths: dict[str, np.ndarray] | None) -> None:
        """Paths to draw on the next frames, e.g. ``{"plan": xy}`` (K, 2); None clears them."""
        self.overlay = dict(paths or {})

    def step(self, action):
        if not self._was_reset:
            raise RuntimeError("RightTurnEnv.step() called before reset(): call reset(seed=...)")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite (NaN/inf are rejected), got {a.tolist()}")
        clipped = np.minimum(np.maximum(a, -1.0), 1.0)
        input_clipped = bool(np.any(clipped != a))
        u = self.action_map.to_physical(clipped)
        cfg = self.config

        self._ego, self._applied = integrate_actuated(
            self._ego, self._applied, u, self._params, cfg.substep, self._n_sub, self._method)
        ego = self._ego
        if self._targets.shape[0]:
            noise = self.np_random.standard_normal((self._targets.shape[0], 2))
            speed = math.hypot(ego[0], ego[1])
            in_lane = geo.in_gamma_lane(ego[3], ego[4])
            traffic_step(self._targets, noise, cfg.dt, self._sigma[0], self._sigma[1],
                         geo.GAMMA_Y, self.scenario.traffic.lane_keeping_gain, self._behaviour,
                         self._idm, ego[3], ego[4], speed, in_lane,
                         self.scenario.traffic.half_length + cfg.vehicle.half_length,
                         self._speed_rate)
        self._time += cfg.dt
        self._steps += 1

        m = self._metrics()
        offset = m["lateral_offset"]
        collision = m["collision"]
        offroad = abs(offset) > 0.5 * geo.LANE_WIDTH + cfg.offroad_margin
        success = (m["region"] == geo.REGION_TARGET_ROAD and ego[3] >= cfg.x_goal
                   and abs(offset) <= 0.5 * geo.LANE_WIDTH)
        progress = m["route_s"] - self._route_s
        self._route_s = m["route_s"]
        rep = vehicle_report(self._ego, self._applied, self._params)
        jerk_lon = float(rep[VR_A_LON] - self._accel_lon) / cfg.dt
        self._accel_lon = float(rep[VR_A_LON])
        v_target = speed_target(m["v_cap"], m["region"], m["route_s"], self._v_cap_entry,
                                cfg.reward.speed_preview_decel)
        terms = reward_terms(
            cfg.reward, progress_m=progress, speed=m["speed"], v_cap=v_target,
            speed_limit=cfg.speed_limit, lateral_offset=offset, half_lane=0.5 * geo.LANE_WIDTH,
            lateral_accel=m["lateral_accel"], comfort_accel=cfg.comfort_accel,
            min_eta=m["min_eta"], action_sq=float(clipped @ clipped), collision=collision,
            offroad=offroad, success=success, accel_lon=float(rep[VR_A_LON]),
            accel_lat=float(rep[VR_A_LAT]),
            tyre_utilisation=float(max(rep[VR_UTIL_F], rep[VR_UTIL_R])), jerk_lon=jerk_lon)
        reward = float(sum(terms.values()))
        terminated = bool(collision or offroad or success)
        truncated = bool(not terminated and self._steps >= self._max_steps)
        info = self._info(m, self._applied, input_clipped, terms, collision, offroad, success,
                          rep)
        if self.render_mode == "human":
            self.render()
        return self._observation(m["_route"]), reward, terminated, truncated, info

    # ------------------------------------------------------------------ internals

    def _spawn_option_rng(self) -> np.random.Generator:
        """The options' generator (sensor noise, dropouts, drawn mu; a second one for mu_hat's
        noise): a child of the seed of ``self.np_random``, so it is fixed by
        ``reset(seed=...)`` but does not consume the traffic's stream. Switching an option on
        therefore leaves the traffic of a seed as it is (paired comparisons with and without
        noise), and mu_hat's noise leaves the target noise of a seed as it is."""
        seed_seq = getattr(self.np_random.bit_generator, "seed_seq", None)
        if seed_seq is None:  # a generator set by hand: fall back to one draw from it
            return np.random.default_rng(int(self.np_random.integers(2**63)))
        return np.random.default_rng(seed_seq.spawn(1)[0])

    def _limit_targets(self) -> None:
        """With ``targets_within_friction`` (v2), this episode's targets brake at most mu g of
        its road: the IDM's braking cap, the driven speed's rate bound and the braking a_j,max
        of the paper's safe region (eta) all become min(max_decel, mu g)."""
        max_decel = self.scenario.traffic.max_decel
        if self.config.targets_within_friction:
            self._speed_rate = float(self._params[P_MU]) * G
            max_decel = min(max_decel, self._speed_rate)
        self._idm[5] = max_decel
        self._metric_params[met.M_A_T] = max_decel

    def _episode_mu(self) -> float:
        """Friction of this episode: the scenario's, else drawn from ``mu_range``, else the
        car's."""
        if self.scenario.mu is not None:
            return float(self.scenario.mu)
        if self.config.mu_range is not None:
            return float(self._option_rng.uniform(*self.config.mu_range))
        return float(self._base_params[P_MU])

    def _observation(self, route: tuple) -> np.ndarray:
        cfg = self.config
        targets = self._targets
        if cfg.sensors.active and targets.shape[0]:
            targets = sense_targets(targets, cfg.sensors, self._option_rng)
        tail = self._no_tail
        if self._has_tail:  # v1: the applied actuator state and the friction estimate
            mu_hat = sense_friction(float(self._params[P_MU]), cfg.sensors, self._mu_rng)
            tail = observation_tail(self.observation_layout.version, self._applied, mu_hat,
                                    self._tail)
        return build_observation(self._ego, targets, cfg.n_target_slots,
                                 cfg.sensing_radius, self._s_goal, self._obs_low, self._obs_high,
                                 route, tail)

    def _metrics(self) -> dict[str, Any]:
        ego, cfg = self._ego, self.config
        route = geo.route_features(ego[3], ego[4])
        offset, _, _, kappa, s, region = route
        speed = math.hypot(ego[0], ego[1])
        if self._targets.shape[0]:
            etas, collision, p_col, ttc, ahead = met.safety_metrics(
                ego, self._targets, self._metric_params)
            min_eta = float(etas.min())
        else:
            etas, collision, p_col, ttc, ahead = np.zeros(0), False, 0.0, math.inf, 0
            min_eta = math.inf
        return {
            "collision": bool(collision), "eta": etas, "min_eta": min_eta,
            "collision_probability": float(p_col), "ttc": float(ttc),
            "lateral_offset": float(offset), "lateral_accel": float(ego[2] * speed),
            "speed": float(speed), "region": int(region), "targets_ahead": int(ahead),
            "route_s": float(s),
            "v_cap": float(geo.v_cap(kappa, region, cfg.comfort_accel, cfg.speed_limit)),
            "_route": route,  # for the observation; not part of info
        }

    def _info(self, m: dict[str, Any], u: np.ndarray, input_clipped: bool,
              terms: dict[str, float], collision: bool, offroad: bool, success: bool,
              rep: np.ndarray | None = None) -> dict:
        info = {k: v for k, v in m.items() if k != "_route"}
        if rep is None:
            rep = vehicle_report(self._ego, u, self._params)
        info.update(accel_lon=float(rep[VR_A_LON]), accel_lat=float(rep[VR_A_LAT]),
                    yaw_accel=float(rep[VR_YAW_ACC]),
                    tyre_utilisation=np.array([rep[VR_UTIL_F], rep[VR_UTIL_R]]),
                    mu=float(self._params[P_MU]))
        info.update(collision=bool(collision), offroad=bool(offroad), success=bool(success),
                    input_clipped=input_clipped, input=np.asarray(u, dtype=np.float64).copy(),
                    time=round(self._time, 10), reward_terms=terms)
        return info

    # ------------------------------------------------------------------ access for tools

    @property
    def ego_state(self) -> np.ndarray:
        """Simulator state of the ego (for plots and tests; policies use the observation)."""
        return self._ego.copy()

    @property
    def target_states(self) -> np.ndarray:
        """Simulator state of the targets, columns ``merge_env.traffic.T_*``."""
        return self._targets.copy()

    @property
    def time(self) -> float:
        return self._time

    # ------------------------------------------------------------------ rendering

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        if self._renderer is None:
            from merge_env.rendering import Renderer

            self._renderer = Renderer(self, human=self.render_mode == "human")
        frame = self._renderer.draw()
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; rebuilt on demand
        return state


if RightTurnEnv.__doc__:
    RightTurnEnv.__doc__ = (
        RightTurnEnv.__doc__
        .replace("{observation_table}", observation_table(6, 1).replace("\n", "\n    "))
        .replace("{action_table_v0}",
                 ActionMap.from_vehicle(default_vehicle(0)).table().replace("\n", "\n    "))
        .replace("{action_table_v1}",
                 ActionMap.from_vehicle(default_vehicle(1)).table().replace("\n", "\n    ")))
