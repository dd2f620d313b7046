"""RightTurn-v0, -v1 and -v2: the Huang & Panagou (ACC 2017) right-turn and merge as a
Gymnasium env.

v0 is the paper's model; v1 the same world with saturating tyres and actuator limits
(docs/model.md §8); v2 v1's physics with a 150 m sight line and targets that brake within
friction (docs/world-v2.md).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from merge_env import world as wd
from merge_env.actions import ActionMap
from merge_env.config import (
    ENV_VERSIONS,
    EnvConfig,
    Scenario,
    default_vehicle,
    load_env_config,
    load_scenario,
)
from merge_env.dynamics import N_STATE, P_MU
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
from merge_env.reward import reward_weights, terms_dict
from merge_env.traffic import N_TARGET_COLS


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
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(self._obs_low, self._obs_high, dtype=np.float32)
        self._ego = np.zeros(N_STATE)
        self._targets = np.zeros((0, N_TARGET_COLS))
        self._etas = np.zeros(0)
        self._no_noise = np.zeros((0, 2))
        # The world kernels' buffers (merge_env.world): its report of the last reset or step
        # (which also carries the route coordinate and a_lon into the next step), scratch.
        self._out = np.zeros(wd.N_OUT)
        self._work = np.zeros((5, N_STATE))
        self._time = 0.0
        self._steps = 0
        self._renderer = None
        self.overlay: dict[str, np.ndarray] = {}  # extra paths to draw (e.g. an MPC plan)
        self._was_reset = False
        self._configure_scenario()

    @property
    def config(self) -> EnvConfig:
        return self._config

    @config.setter
    def config(self, cfg: EnvConfig) -> None:
        # The compiled step reads the config as packed vectors: re-pack them on every change
        # (the training curriculum replaces the config between episodes).
        self._config = cfg
        self._rw = reward_weights(cfg.reward)
        if hasattr(self, "scenario"):
            self._configure_scenario()
            if self._was_reset:  # mid-episode: keep this episode's target braking
                wd.limit_targets(self._params, self._wp, self._idm, self._metric_params)

    # ------------------------------------------------------------------ scenario

    def _configure_scenario(self) -> None:
        sc, cfg = self.scenario, self.config
        self._wp = wd.world_params(cfg, sc)
        self._metric_params = wd.metric_params(cfg, sc)
        self._idm = wd.idm_params(sc)
        self._start, self._fixed_targets, self._stream = wd.scenario_arrays(sc)
        self._n_draws = wd.start_draws(self._start, self._stream)
        self._max_steps = int(self._wp[wd.WP_MAX_STEPS])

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
        # The start's uniform draws, in the order merge_env.world.start_state takes them
        # (Generator.uniform(lo, hi) is lo + (hi - lo) * random(), so one call of n draws).
        draws = self.np_random.random(self._n_draws)
        self._ego = np.zeros(N_STATE)
        self._targets = wd.new_targets(wd.n_start_targets(self._fixed_targets, self._stream))
        self._etas = np.zeros(self._targets.shape[0])
        self._was_reset = True
        if self.config.sensors.active or self.config.mu_range is not None:
            self._option_rng = self._spawn_option_rng()
        if self.config.sensors.mu_noise > 0:
            self._mu_rng = self._spawn_option_rng()  # the next child: a stream of its own
        self._params = self._base_params.copy()
        self._params[P_MU] = self._episode_mu()
        self._applied = np.zeros(2)
        self._time, self._steps = 0.0, 0
        self.overlay = {}
        wd.world_reset(self._start, self._fixed_targets, self._stream, draws, self._ego,
                       self._applied, self._params, self._targets, self._metric_params,
                       self._wp, self._idm, self._etas, self._out)
        obs = self._observation()
        info = self._info(False, {})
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
        n = self._targets.shape[0]
        noise = self.np_random.standard_normal((n, 2)) if n else self._no_noise
        self._steps += 1
        out = self._out
        wd.world_step(self._ego, self._applied, u, float(clipped @ clipped), self._params,
                      self._targets, noise, self._steps, self._wp, self._metric_params,
                      self._idm, self._rw, self._work, self._etas, out)
        self._time += self.config.dt
        info = self._info(input_clipped, terms_dict(out[wd.O_TERMS:]))
        if self.render_mode == "human":
            self.render()
        return (self._observation(), float(out[wd.O_REWARD]), bool(out[wd.O_TERMINATED]),
                bool(out[wd.O_TRUNCATED]), info)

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

    def _episode_mu(self) -> float:
        """Friction of this episode: the scenario's, else drawn from ``mu_range``, else the
        car's."""
        if self.scenario.mu is not None:
            return float(self.scenario.mu)
        if self.config.mu_range is not None:
            return float(self._option_rng.uniform(*self.config.mu_range))
        return float(self._base_params[P_MU])

    def _route(self) -> tuple[float, float, float, float, float, int]:
        """geometry.route_features of the ego position, as the last world kernel found it."""
        o = self._out
        return (float(o[wd.O_OFFSET]), float(o[wd.O_ROUTE_DIST]), float(o[wd.O_REF_HEADING]),
                float(o[wd.O_KAPPA]), float(o[wd.O_ROUTE_S]), int(o[wd.O_REGION]))

    def _observation(self) -> np.ndarray:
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
                                 self._route(), tail)

    def _info(self, input_clipped: bool, terms: dict[str, float]) -> dict:
        """The step's info from the world kernel's report (merge_env.world ``O_*``)."""
        o = self._out.tolist()
        return {
            "collision": bool(o[wd.O_COLLISION]), "eta": self._etas.copy(),
            "min_eta": o[wd.O_MIN_ETA], "collision_probability": o[wd.O_PCOL],
            "ttc": o[wd.O_TTC], "lateral_offset": o[wd.O_OFFSET],
            "lateral_accel": o[wd.O_LAT_ACCEL], "speed": o[wd.O_SPEED],
            "region": int(o[wd.O_REGION]), "targets_ahead": int(o[wd.O_AHEAD]),
            "route_s": o[wd.O_ROUTE_S], "v_cap": o[wd.O_V_CAP],
            "accel_lon": o[wd.O_A_LON], "accel_lat": o[wd.O_A_LAT],
            "yaw_accel": o[wd.O_YAW_ACC],
            "tyre_utilisation": np.array([o[wd.O_UTIL_F], o[wd.O_UTIL_R]]),
            "mu": float(self._params[P_MU]),
            "offroad": bool(o[wd.O_OFFROAD]), "success": bool(o[wd.O_SUCCESS]),
            "input_clipped": input_clipped, "input": self._applied.copy(),
            "time": round(self._time, 10), "reward_terms": terms,
        }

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
