"""A safety shield for any policy (docs/model.md §9, issue 21): ``<spec>+shield``.

Each step the shield decodes the observation (the ego state; on v1 the applied actuator state
and the friction estimate mu_hat, on v0 the last command it executed itself and mu_hat = 1),
builds the targets' estimates (the observation's slots with the sensor's measurement covariance,
or the shared Kalman tracker's estimates) and asks the safety core's verifier
(:class:`merge_env.safety.verifier.FailSafeVerifier`) whether the proposed action leaves a
fail-safe manoeuvre from the state it leads to (``check_action``). If it does, the action is
executed as proposed. If not, the shield executes the fail-safe the core chooses
(:func:`merge_env.safety.choice.choose_failsafe`): the verified one (``prefer``-red if both
are; *clear* once committed), or, with neither verified, *stop* if the car can still stop
before road gamma's lane, else *clear*.

Three layers:

* :class:`Shield`: the per-episode decision (pure in its inputs, with the v0 command memory and
  the optional tracker as its only state);
* :class:`ShieldedPolicy`: wraps a policy with SB3's ``predict`` contract (the registry's
  ``<spec>+shield``); the last decision is ``last_shield`` (like the MPC's ``last_solve``) and
  the episode's counts are ``shield_stats``;
* :class:`ShieldWrapper`: a Gymnasium wrapper applying the same shield during training; each
  intervention costs ``penalty`` in the reward, reported as ``info["reward_terms"]["shield"]``.

``merge_env`` never imports this module (agents sit above the env).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from merge_agents.base import Policy, as_batch
from merge_env.actions import ActionMap
from merge_env.observation import decode_observation
from merge_env.road_map import RoadMap
from merge_env.safety.choice import choose_failsafe
from merge_env.safety.verifier import FailSafeConfig, FailSafeVerifier, TargetSet

SHIELD_SUFFIX = "+shield"


@dataclass(frozen=True)
class ShieldConfig:
    """Constants of the shield (docs/shield.md)."""

    # Targets from the shared constant-velocity Kalman filter (merge_env.perception) instead of
    # the raw slots: coasts through dropouts and adds the estimate's covariance to the occupancy.
    track: bool = False
    # Which fail-safe the shield executes when both are verified: "stop" keeps the ego behind
    # the stop line (the conservative choice); "clear" continues through the conflict zone.
    prefer: str = "stop"
    # The verifier's constants (docs/safety-core.md).
    failsafe: FailSafeConfig = field(default_factory=FailSafeConfig)

    def __post_init__(self) -> None:
        if self.prefer not in ("stop", "clear"):
            raise ValueError(f"shield.prefer must be one of ['stop', 'clear'], got "
                             f"{self.prefer!r}")
        if not isinstance(self.track, bool):
            raise ValueError(f"shield.track must be a bool, got {self.track!r}")


@dataclass(frozen=True)
class ShieldDecision:
    """One step's decision: the executed action, whether it replaced the proposal, and why."""

    action: np.ndarray  # executed, normalised in [-1, 1]^2 (the proposal if not intervened)
    proposed: np.ndarray  # the wrapped policy's action
    intervened: bool
    mode: str  # "policy", "stop" or "clear"
    reason: str  # "ok", or why the proposal was rejected and what the fail-safe found
    verified: bool  # the executed action is a verified one (False: no fail-safe was verified)

    def as_dict(self) -> dict[str, Any]:
        return {"intervened": self.intervened, "mode": self.mode, "reason": self.reason,
                "verified": self.verified, "proposed": self.proposed.tolist(),
                "action": self.action.tolist()}


def split_shield_spec(spec: str) -> tuple[str, bool]:
    """``("ppo", True)`` for ``"ppo+shield"``; ``(spec, False)`` otherwise."""
    if spec.endswith(SHIELD_SUFFIX):
        return spec[: -len(SHIELD_SUFFIX)], True
    return spec, False


class Shield:
    """The per-episode shield of one env (module docstring). Call :meth:`reset` at every
    episode start and :meth:`decide` once per step with that step's observation."""

    def __init__(self, verifier: FailSafeVerifier, config: ShieldConfig | None = None,
                 position_noise: float = 0.0, velocity_noise: float = 0.0,
                 tracker_config: Any = None) -> None:
        self.verifier = verifier
        self.config = config or ShieldConfig()
        self.action_map: ActionMap = verifier.action_map
        self.position_noise = float(position_noise)
        self.velocity_noise = float(velocity_noise)
        self._tracker = None
        if self.config.track:
            from merge_env.perception import TargetTracker

            self._tracker = TargetTracker(tracker_config)
        self._last_command = np.zeros(2)  # v0: the physical command executed last [N, rad]
        self.reset()

    @classmethod
    def for_env(cls, env_config: Any, traffic: Any = None,
                config: ShieldConfig | None = None) -> Shield:
        """The shield for an env's ``EnvConfig`` and a scenario's ``TrafficConfig``."""
        cfg = config or ShieldConfig()
        verifier = FailSafeVerifier.from_env_config(env_config, traffic, cfg.failsafe)
        tracker_cfg = None
        if cfg.track:
            from merge_env.perception import TrackerConfig

            tracker_cfg = TrackerConfig.from_env(env_config, traffic)
        sensors = env_config.sensors
        return cls(verifier, cfg, sensors.position_noise, sensors.velocity_noise, tracker_cfg)

    def reset(self) -> None:
        self._last_command = np.zeros(2)
        self._committed = False  # past the point where stop is verified (choose_failsafe)
        if self._tracker is not None:
            self._tracker.reset()
        self.steps = 0
        self.interventions = 0
        self.last: ShieldDecision | None = None

    def targets(self, obs: np.ndarray, decoded: Any = None) -> TargetSet:
        """The targets the verifier checks: the tracker's estimates, or the observation's
        slots with the sensor's measurement covariance (``TargetSet.from_observation``'s
        model, built from ``decoded`` if given so the observation is decoded once)."""
        if self._tracker is not None:
            self._tracker.update(obs)
            return self._tracker.target_set()
        if decoded is None:
            return TargetSet.from_observation(obs, self.position_noise, self.velocity_noise)
        return TargetSet.from_slots(decoded.targets, self.position_noise, self.velocity_noise)

    def decide(self, obs: np.ndarray, proposed: np.ndarray) -> ShieldDecision:
        """The action to execute for ``proposed`` at observation ``obs``."""
        d = decode_observation(obs)
        ego = d.ego_state
        applied = d.applied_input if d.applied_input is not None else self._last_command
        mu_hat = d.mu_hat if d.mu_hat is not None else 1.0
        targets = self.targets(obs, d)
        prop = np.asarray(proposed, dtype=np.float64).reshape(-1)
        ver = self.verifier
        if prop.shape == (2,) and np.all(np.isfinite(prop)):
            chk = ver.check_action(ego, applied, prop, targets, mu_hat)
            ok, why = chk.safe, _rejection(chk.verdict)
        else:  # a broken proposal is never executed
            ok, why = False, "invalid action"
        if ok:
            dec = ShieldDecision(prop.copy(), prop.copy(), False, "policy", "ok", True)
            self._committed = not chk.verdict.stop_safe
        else:
            pick = choose_failsafe(ver, ego, applied, targets, mu_hat, self._committed,
                                   self.config.prefer)
            self._committed = pick.committed
            v = pick.verdict
            reason = why if pick.verified else (
                f"{why}; no fail-safe verified (stop: {v.stop_reason}, clear: "
                f"{v.clear_reason})")
            dec = ShieldDecision(pick.action, prop.copy(), True, pick.mode, reason,
                                 pick.verified)
        self._last_command = self.action_map.to_physical(np.clip(dec.action, -1.0, 1.0))
        self.steps += 1
        self.interventions += int(dec.intervened)
        self.last = dec
        return dec

    @property
    def stats(self) -> dict[str, Any]:
        return {"shield_interventions": int(self.interventions),
                "shield_intervention_fraction": (self.interventions / self.steps
                                                 if self.steps else 0.0)}


def _rejection(v: Any) -> str:
    """Why ``check_action`` rejected a step (for the decision's reason)."""
    if v.safe:
        return "ok"
    return f"no fail-safe after the step (stop: {v.stop_reason}, clear: {v.clear_reason})"


class ShieldedPolicy(Policy):
    """``inner`` (any SB3-``predict`` policy) behind a :class:`Shield` per batch index."""

    rejects_invalid_observation = False  # the inner policy decides (it may degrade safely)

    def __init__(self, inner: Any, env_config: Any, traffic: Any = None,
                 config: ShieldConfig | None = None, road_map: RoadMap | None = None) -> None:
        super().__init__(road_map or getattr(inner, "road_map", None))
        self.inner = inner
        self.name = f"{getattr(inner, 'name', 'policy')}{SHIELD_SUFFIX}"
        self.env_config, self.traffic = env_config, traffic
        self.config = config or ShieldConfig()
        self._shields: dict[int, Shield] = {}

    # The evaluation re-seeds a stochastic policy through ``rng`` / ``seed`` and reads the
    # MPC's plan through ``last_solve``: forward them to the wrapped policy.
    @property
    def rng(self) -> Any:
        return getattr(self.inner, "rng", None)

    @rng.setter
    def rng(self, value: Any) -> None:
        self.inner.rng = value

    def seed(self, seed: int) -> None:
        fn = getattr(self.inner, "seed", None)
        if callable(fn):
            fn(seed)

    @property
    def last_solve(self) -> Any:
        return getattr(self.inner, "last_solve", None)

    @property
    def last_shield(self) -> ShieldDecision | None:
        """The shield's last decision of batch index 0 (the evaluation's single env)."""
        sh = self._shields.get(0)
        return sh.last if sh is not None else None

    @property
    def shield_stats(self) -> dict[str, Any]:
        sh = self._shields.get(0)
        return sh.stats if sh is not None else {"shield_interventions": 0,
                                                 "shield_intervention_fraction": 0.0}

    def _shield(self, i: int) -> Shield:
        if i not in self._shields:
            self._shields[i] = Shield.for_env(self.env_config, self.traffic, self.config)
        return self._shields[i]

    def reset(self) -> None:
        super().reset()
        for sh in self._shields.values():
            sh.reset()
        fn = getattr(self.inner, "reset", None)
        if callable(fn):
            fn()

    def act(self, obs: np.ndarray, slot: Any) -> np.ndarray:  # pragma: no cover - unused
        raise NotImplementedError("ShieldedPolicy.predict decides for the whole batch")

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, Any]:
        batch, single, starts = as_batch(observation, episode_start)
        proposed, state = self.inner.predict(observation, state=state,
                                             episode_start=episode_start,
                                             deterministic=deterministic)
        proposed = np.asarray(proposed, dtype=np.float64).reshape(len(batch), 2)
        out = np.empty((len(batch), 2), dtype=np.float32)
        for i, o in enumerate(batch):
            sh = self._shield(i)
            if starts[i]:
                sh.reset()
            out[i] = sh.decide(o, proposed[i]).action
        return (out[0] if single else out), state


class ShieldWrapper(gym.Wrapper):
    """The same shield during training: the agent's action is replaced by the fail-safe when
    it leaves none, and each intervention adds ``-penalty`` to the reward as the named term
    ``shield`` of ``info["reward_terms"]`` (merge_env/reward.py's convention; 0 on the other
    steps). ``info["shield"]`` carries the decision (:meth:`ShieldDecision.as_dict`)."""

    def __init__(self, env: gym.Env, penalty: float = 1.0,
                 config: ShieldConfig | None = None) -> None:
        super().__init__(env)
        if not (np.isfinite(penalty) and 0.0 <= penalty <= 1000.0):
            raise ValueError(f"shield.penalty must be a finite number in [0, 1000], got "
                             f"{penalty!r}")
        self.penalty = float(penalty)
        self.config = config or ShieldConfig()
        self._shield: Shield | None = None
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        base = self.env.unwrapped
        # Rebuilt when the scenario's traffic (noise model) or the env's config changes, by
        # value: the training mix hands every episode a new scenario object (often equal).
        key = (base.config, base.scenario.traffic)
        if self._shield is None or getattr(self, "_key", None) != key:
            self._shield = Shield.for_env(base.config, base.scenario.traffic, self.config)
            self._key = key
        self._shield.reset()
        self._obs = np.asarray(obs, dtype=np.float64)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._shield is None or self._obs is None:
            raise RuntimeError("ShieldWrapper.step before reset")
        dec = self._shield.decide(self._obs, np.asarray(action, dtype=np.float64))
        obs, reward, terminated, truncated, info = self.env.step(
            dec.action.astype(np.float32))
        term = -self.penalty if dec.intervened else 0.0
        info = dict(info)
        info["reward_terms"] = {**info.get("reward_terms", {}), "shield": term}
        info["shield"] = dec.as_dict()
        self._obs = np.asarray(obs, dtype=np.float64)
        return obs, float(reward) + term, terminated, truncated, info
