"""``RightTurnVectorEnv``: n RightTurn worlds of one id as a Gymnasium 1.x ``VectorEnv``.

World i after ``reset(seed=s)`` plays the episode ``gym.make(id)`` plays after
``reset(seed=s)``, byte for byte (observations, rewards, terminated, truncated, the info
metrics): both run merge_env.world's kernels, and each world draws from a compiled copy of the
single env's generator (merge_env.vector.rng). One ``step`` is one parallel compiled call over
the worlds (merge_env.vector.kernel); autoreset is Gymnasium's default next-step mode
(``metadata["autoreset_mode"]``).

Not supported (a ValueError names them): the sensor options that draw noise in the
observation (``sensors.position_noise``, ``velocity_noise``, ``dropout``, ``mu_noise``) and
rendering. ``mu_range``, a scenario's ``mu`` and ``sensors.mu_bias`` are.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numba as nb
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import merge_env  # noqa: F401  (registers the ids)
from merge_env import world as wd
from merge_env.config import load_scenario
from merge_env.dynamics import N_STATE, P_MU
from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS
from merge_env.reward import TERMS, reward_weights
from merge_env.traffic import N_TARGET_COLS
from merge_env.vector import kernel as kn
from merge_env.vector.rng import MAX_ENTROPY_WORDS, N_RNG, entropy_words

# The tail the kernel writes after the target slots (merge_env.observation.TAIL_GROUPS).
_KERNEL_TAIL = ["actuator.force", "actuator.steer", "friction.mu_hat"]
# The single env's info keys, in its order (RightTurnEnv._info).
INFO_KEYS = ("collision", "eta", "min_eta", "collision_probability", "ttc", "lateral_offset",
             "lateral_accel", "speed", "region", "targets_ahead", "route_s", "v_cap",
             "accel_lon", "accel_lat", "yaw_accel", "tyre_utilisation", "mu", "offroad",
             "success", "input_clipped", "input", "time", "reward_terms")
_INFO_COLUMNS = {
    "collision": (wd.O_COLLISION, bool), "min_eta": (wd.O_MIN_ETA, float),
    "collision_probability": (wd.O_PCOL, float), "ttc": (wd.O_TTC, float),
    "lateral_offset": (wd.O_OFFSET, float), "lateral_accel": (wd.O_LAT_ACCEL, float),
    "speed": (wd.O_SPEED, float), "region": (wd.O_REGION, int),
    "targets_ahead": (wd.O_AHEAD, int), "route_s": (wd.O_ROUTE_S, float),
    "v_cap": (wd.O_V_CAP, float), "accel_lon": (wd.O_A_LON, float),
    "accel_lat": (wd.O_A_LAT, float), "yaw_accel": (wd.O_YAW_ACC, float),
    "offroad": (wd.O_OFFROAD, bool), "success": (wd.O_SUCCESS, bool),
}


def check_batchable(config: Any) -> None:
    """Raise ValueError if ``config`` (an EnvConfig) uses an option the batched env does not
    reproduce: the sensor noise and dropouts draw from generators inside the observation."""
    s = config.sensors
    bad = [name for name in ("position_noise", "velocity_noise", "dropout", "mu_noise")
           if getattr(s, name) > 0]
    if bad:
        raise ValueError(
            "the batched env does not support the sensor options "
            + ", ".join(f"env_config.sensors.{b}" for b in bad)
            + " (they draw noise inside the observation); use gym.make for them")


class RightTurnVectorEnv(VectorEnv):
    """``num_envs`` worlds of ``env_id`` (``scenario``, ``env_config`` as for ``gym.make``).

    ``info_metrics=False`` leaves out the per-step metrics of ``info`` (training does not read
    them; they cost a few numpy copies per step). ``threads`` sets numba's thread count for
    this process (default: numba's, one per core)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, env_id: str = DEFAULT_ENV_ID, scenario: Any = "paper-1",
                 env_config: Any = None, *, info_metrics: bool = True,
                 threads: int | None = None) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if env_id not in ENV_IDS:
            raise ValueError(f"env id must be one of {list(ENV_IDS)}, got {env_id!r}")
        if threads is not None:
            nb.set_num_threads(int(threads))
        # The id's own construction resolves the config and the spaces (one owner).
        template = gym.make(env_id, scenario=scenario, env_config=env_config).unwrapped
        check_batchable(template.config)
        tail = [f[0] for f in template.observation_layout.tail_fields()]
        if tail and tail != _KERNEL_TAIL:
            raise ValueError(f"{env_id}: observation tail {tail} is not the batched kernel's "
                             f"{_KERNEL_TAIL}")
        self.env_id, self.version = env_id, template.version
        self.config, self.scenario = template.config, template.scenario
        self.num_envs = num_envs
        self.info_metrics = bool(info_metrics)
        self.single_observation_space = template.observation_space
        self.single_action_space = template.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_layout = template.observation_layout
        self._obs_low, self._obs_high = template._obs_low, template._obs_high
        self._act_low = np.array(template.action_map.low)
        self._act_high = np.array(template.action_map.high)
        self._base_params = template._base_params.copy()
        self._rw = reward_weights(self.config.reward)
        template.close()
        n = num_envs
        self._ego = np.zeros((n, N_STATE))
        self._applied = np.zeros((n, 2))
        self._command = np.zeros((n, 2))
        self._params = np.tile(self._base_params, (n, 1))
        self._work = np.zeros((n, 5, N_STATE))
        self._out = np.zeros((n, wd.N_OUT))
        self._rng = np.zeros((n, N_RNG), dtype=np.uint64)
        self._entropy = np.zeros((n, MAX_ENTROPY_WORDS), dtype=np.uint32)
        self._ent_len = np.zeros(n, dtype=np.int64)  # 0: never seeded
        self._spawned = np.zeros(n, dtype=np.int64)
        self._seed_next = np.zeros((n, MAX_ENTROPY_WORDS), dtype=np.uint32)
        self._seed_len = np.zeros(n, dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._time = np.zeros(n)
        self._pending = np.zeros(n, dtype=np.bool_)
        self._nt = np.zeros(n, dtype=np.int64)
        self._tail = np.zeros((n, len(tail)))
        self._obs = np.zeros((n, self.observation_layout.size), dtype=np.float32)
        self._reward = np.zeros(n)
        self._terminated = np.zeros(n, dtype=np.bool_)
        self._truncated = np.zeros(n, dtype=np.bool_)
        self._input_clipped = np.zeros(n, dtype=np.bool_)
        self._was_reset = np.zeros(n, dtype=np.bool_)
        self._capacity = -1
        self._targets = self._etas = self._noise = self._draws = np.zeros(0)
        self._configure()
        self._started = False

    # ------------------------------------------------------------------ configuration

    def _configure(self) -> None:
        """Pack the current config and scenario (worlds take them at their next reset)."""
        cfg, sc = self.config, self.scenario
        self._wp0 = wd.world_params(cfg, sc)
        self._mp0 = wd.metric_params(cfg, sc)
        self._idm0 = wd.idm_params(sc)
        self._start, self._fixed, self._stream = wd.scenario_arrays(sc)
        self._n_draws = wd.start_draws(self._start, self._stream)
        n = self.num_envs
        if not hasattr(self, "_wp"):
            self._wp = np.tile(self._wp0, (n, 1))
            self._mp = np.tile(self._mp0, (n, 1))
            self._idm = np.tile(self._idm0, (n, 1))
        # The single env's _episode_mu: the scenario's, else drawn from mu_range (from the
        # option generator, spawned whenever mu_range is set), else the car's.
        self._spawn_on_reset = cfg.mu_range is not None
        if sc.mu is not None:
            self._mu_mode, self._mu = kn.MU_SCENARIO, np.array([float(sc.mu), 0.0])
        elif cfg.mu_range is not None:
            self._mu_mode, self._mu = kn.MU_RANGE, np.array(cfg.mu_range, dtype=np.float64)
        else:
            self._mu_mode, self._mu = kn.MU_CAR, np.zeros(2)
        capacity = wd.n_start_targets(self._fixed, self._stream)
        if capacity > self._capacity:  # grow the target rows (running worlds keep theirs)
            old = self._targets
            self._targets = np.zeros((n, capacity, N_TARGET_COLS))
            if old.ndim == 3:
                self._targets[:, :old.shape[1]] = old
            self._etas = np.zeros((n, capacity))
            self._noise = np.zeros((n, capacity, 2))
            self._capacity = capacity
        if self._draws.ndim != 2 or self._draws.shape[1] < self._n_draws:
            self._draws = np.zeros((n, max(self._n_draws, 1)))

    def set_scenario(self, scenario: Any) -> None:
        """Worlds start their next episodes in ``scenario`` (as ``reset(options={"scenario":
        ...})`` of the single env, at each world's next reset)."""
        self.scenario = load_scenario(scenario)
        self._configure()

    def set_config(self, config: Any) -> None:
        """Worlds play their next episodes with ``config`` (an EnvConfig of the same car and
        layout, e.g. another offroad_margin)."""
        check_batchable(config)
        if (config.vehicle != self.config.vehicle
                or config.n_target_slots != self.config.n_target_slots):
            raise ValueError("set_config: the car and the observation layout are fixed at "
                             "construction")
        self.config = config
        self._rw = reward_weights(config.reward)
        self._configure()

    def queue_seeds(self, seeds: np.ndarray | list[int], mask: np.ndarray | None = None
                    ) -> None:
        """Seed each world's next reset (an autoreset included) with ``seeds[i]`` instead of
        continuing its stream: the batched evaluation's seed schedule."""
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        seeds = list(seeds)
        if len(seeds) != len(idx):
            raise ValueError(f"queue_seeds: {len(idx)} seeds needed, got {len(seeds)}")
        for i, s in zip(idx.tolist(), seeds, strict=True):
            w = entropy_words(s)
            self._seed_next[i, :] = 0
            self._seed_next[i, :len(w)] = w
            self._seed_len[i] = len(w)

    # ------------------------------------------------------------------ VectorEnv API

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if "scenario" in options:
            self.set_scenario(options.pop("scenario"))
        if options:
            raise ValueError(f"reset options: unknown key(s) {sorted(options)} "
                             "(allowed: ['reset_mask', 'scenario'])")
        n = self.num_envs
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        elif not (isinstance(mask, np.ndarray) and mask.shape == (n,) and mask.dtype == np.bool_
                  and mask.any()):
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) with "
                             "a True entry")
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed list must have num_envs={n} entries, got {len(seeds)}")
        for i in np.flatnonzero(mask).tolist():
            s = seeds[i]
            if s is None and self._ent_len[i] == 0:
                # Never seeded: fresh entropy, as gymnasium's np_random(None).
                s = int(np.random.SeedSequence().entropy)
            if s is not None:
                w = entropy_words(s)
                self._seed_next[i, :] = 0
                self._seed_next[i, :len(w)] = w
                self._seed_len[i] = len(w)
        self._pending[mask] = True
        self._step_kernel(np.zeros((n, 2), dtype=np.float32), resets_only=True)
        self._started = True
        self._input_clipped[mask] = False
        infos = self._infos(mask, reset=mask) if self.info_metrics else {}
        return self._obs.copy(), infos

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("RightTurnVectorEnv.step() called before reset()")
        a = np.asarray(actions)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        bad = ~np.isfinite(a).all(axis=1) & ~self._pending
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"action must be finite (NaN/inf are rejected), got "
                             f"{a[i].tolist()} for world {i}")
        self._step_kernel(a, resets_only=False)
        infos = self._infos(np.ones(self.num_envs, dtype=np.bool_), reset=self._was_reset) \
            if self.info_metrics else {}
        return (self._obs.copy(), self._reward.copy(), self._terminated.copy(),
                self._truncated.copy(), infos)

    def _step_kernel(self, actions: np.ndarray, resets_only: bool) -> None:
        kn.batch_step(actions, self._act_low, self._act_high, self._rw, self._seed_next,
                      self._seed_len, self._entropy, self._ent_len, self._spawned, self._rng,
                      self._draws, self._n_draws, self._start, self._fixed, self._stream,
                      self._base_params, self._mu_mode, self._mu, self._spawn_on_reset,
                      self._wp0, self._mp0, self._idm0, self._wp, self._mp, self._idm,
                      self._ego, self._applied, self._params, self._targets, self._nt,
                      self._etas, self._noise, self._command, self._work, self._out,
                      self._steps, self._time, self._pending, self._tail, self._obs_low,
                      self._obs_high, self._obs, self._reward, self._terminated,
                      self._truncated, self._input_clipped, self._was_reset, resets_only)

    # ------------------------------------------------------------------ info

    def _infos(self, mask: np.ndarray, reset: np.ndarray) -> dict[str, Any]:
        """The single env's info keys as Gymnasium batches them (an array per key and a
        ``_key`` mask); ``reward_terms`` is empty for worlds that were just reset."""
        o = self._out
        infos: dict[str, Any] = {}
        for key in INFO_KEYS:
            if key in _INFO_COLUMNS:
                col, kind = _INFO_COLUMNS[key]
                value = o[:, col].astype(kind) if kind is not float else o[:, col].copy()
            elif key == "eta":
                value = self._etas.copy()
            elif key == "tyre_utilisation":
                value = o[:, [wd.O_UTIL_F, wd.O_UTIL_R]].copy()
            elif key == "mu":
                value = self._params[:, P_MU].copy()
            elif key == "input_clipped":
                value = self._input_clipped.copy()
            elif key == "input":
                value = self._applied.copy()
            elif key == "time":
                value = np.array([round(t, 10) for t in self._time.tolist()])
            else:  # reward_terms
                live = mask & ~reset
                infos[key] = {t: o[:, wd.O_TERMS + k].copy() for k, t in enumerate(TERMS)}
                infos[key].update({f"_{t}": live.copy() for t in TERMS})
                infos[f"_{key}"] = live.copy()
                continue
            infos[key] = value
            infos[f"_{key}"] = mask.copy()
        return infos

    def end_flags(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each world's (collision, offroad, success) after the last step (what ended the
        episodes that ended), with or without the info metrics."""
        o = self._out
        return (o[:, wd.O_COLLISION] != 0.0, o[:, wd.O_OFFROAD] != 0.0,
                o[:, wd.O_SUCCESS] != 0.0)

    @property
    def ego_states(self) -> np.ndarray:
        """Simulator state of every world's ego (n, 6), as RightTurnEnv.ego_state."""
        return self._ego.copy()

    @property
    def target_states(self) -> np.ndarray:
        """Every world's targets (n, capacity, 7); rows past ``n_targets`` are unused."""
        return self._targets.copy()

    @property
    def n_targets(self) -> np.ndarray:
        """Each world's target count this episode."""
        return self._nt.copy()

    @property
    def was_reset(self) -> np.ndarray:
        """The worlds the last ``step`` reset (next-step autoreset): their observation and
        info are the new episode's start."""
        return self._was_reset.copy()

    def close_extras(self, **kwargs: Any) -> None:
        pass


