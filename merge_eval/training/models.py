"""Building the stable-baselines3 algorithm (PPO, SAC, TD3) a :class:`TrainConfig` describes:
learning-rate schedules, activations, and the untrained policy's mean action."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from merge_eval.training.config import TrainConfig


def activation(name: str) -> type:
    """The torch.nn activation class named in the config (config.ACTIVATIONS)."""
    import torch.nn as nn

    return {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}[name]


def schedule(lr: float, kind: str) -> float | Callable[[float], float]:
    """A constant learning rate, or one decaying linearly to 0 at the end of ``n_timesteps``."""
    if kind == "linear":
        return lambda progress_remaining: lr * progress_remaining
    return lr


def build_model(cfg: TrainConfig, venv: Any, tensorboard_log: str | None = None) -> Any:
    """The SB3 algorithm object described by ``cfg`` on ``venv``."""
    from stable_baselines3 import PPO, SAC, TD3

    hp = cfg.hyperparameters
    common = dict(policy=cfg.policy, env=venv, seed=cfg.seed, device=cfg.device, verbose=0,
                  tensorboard_log=tensorboard_log, gamma=hp.gamma,
                  learning_rate=schedule(hp.learning_rate, hp.lr_schedule))
    if cfg.algo == "ppo":
        pk = dict(net_arch=dict(pi=list(hp.net_arch), vf=list(hp.net_arch)),
                  activation_fn=activation(hp.activation_fn), log_std_init=hp.log_std_init,
                  ortho_init=hp.ortho_init)
        return PPO(**common, n_steps=hp.n_steps, batch_size=hp.batch_size, n_epochs=hp.n_epochs,
                   gae_lambda=hp.gae_lambda, clip_range=hp.clip_range, ent_coef=hp.ent_coef,
                   vf_coef=hp.vf_coef, max_grad_norm=hp.max_grad_norm, target_kl=hp.target_kl,
                   policy_kwargs=pk)
    pk = dict(net_arch=list(hp.net_arch), activation_fn=activation(hp.activation_fn))
    off = dict(buffer_size=hp.buffer_size, learning_starts=hp.learning_starts,
               batch_size=hp.batch_size, tau=hp.tau, train_freq=hp.train_freq,
               gradient_steps=hp.gradient_steps, policy_kwargs=pk)
    if cfg.algo == "sac":
        ent = hp.ent_coef if hp.ent_coef.startswith("auto") else float(hp.ent_coef)
        te = hp.target_entropy if hp.target_entropy == "auto" else float(hp.target_entropy)
        model = SAC(**common, **off, ent_coef=ent, target_entropy=te, use_sde=hp.use_sde)
    else:
        from stable_baselines3.common.noise import NormalActionNoise

        n_act = venv.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(n_act), hp.action_noise_std * np.ones(n_act))
        model = TD3(**common, **off, action_noise=noise, policy_delay=hp.policy_delay,
                    target_policy_noise=hp.target_policy_noise,
                    target_noise_clip=hp.target_noise_clip)
    if cfg.demonstrations.steps:
        attach_demonstrations(model, cfg)
    return model


class Demonstrator:
    """The demonstration policy of an off-policy run (:class:`DemonstrationConfig`): actions
    for the vec env's raw observations, one policy slot per env, reset at each env's episode
    start (SB3's ``dones``: a done env's next observation is its new episode's first)."""

    def __init__(self, cfg: TrainConfig) -> None:
        from merge_agents.registry import make_policy
        from merge_env.config import load_scenario

        self.steps = cfg.demonstrations.steps
        scenario = load_scenario(cfg.env.scenario)
        self.policy = make_policy(cfg.demonstrations.policy, None, cfg.seed,
                                  env_config=cfg.env.env_config, traffic=scenario.traffic)
        self.starts = np.ones(cfg.n_envs, dtype=bool)

    def actions(self, raw_obs: np.ndarray) -> np.ndarray:
        a, _ = self.policy.predict(raw_obs, episode_start=self.starts)
        self.starts[:] = False
        return np.clip(np.asarray(a, dtype=np.float32).reshape(len(raw_obs), -1), -1.0, 1.0)


def attach_demonstrations(model: Any, cfg: TrainConfig) -> None:
    """Let ``model`` (SAC / TD3) act with the demonstrator for its first
    ``cfg.demonstrations.steps`` env steps. SB3's own collection stores the transitions (the
    normalised action, the raw observation), so the replay buffer and VecNormalize's
    statistics see them as any other; ``dones`` are read where SB3 stores them. The
    demonstrator is not saved with the model (a resumed run goes on without it)."""
    import types

    demo = Demonstrator(cfg)
    sample, store = model._sample_action, model._store_transition

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        if self.num_timesteps >= demo.steps:
            return sample(learning_starts, action_noise, n_envs)
        raw = (self._last_original_obs if self._vec_normalize_env is not None
               else self._last_obs)
        scaled = self.policy.scale_action(demo.actions(np.asarray(raw)))
        return self.policy.unscale_action(scaled), scaled

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos):
        demo.starts |= np.asarray(dones, dtype=bool)
        return store(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def _excluded_save_params(self):
        return [*type(self)._excluded_save_params(self), *_DEMO_ATTRS]

    model._sample_action = types.MethodType(_sample_action, model)
    model._store_transition = types.MethodType(_store_transition, model)
    model._excluded_save_params = types.MethodType(_excluded_save_params, model)
    model.demonstrator = demo


# what attach_demonstrations adds to the model: never pickled into model.zip
_DEMO_ATTRS = ("_sample_action", "_store_transition", "_excluded_save_params", "demonstrator")


def set_initial_action(model: Any, algo: str, action: tuple[float, float]) -> None:
    """Set the bias of the policy's last layer so the untrained mean action is ``action``.

    PPO's Gaussian mean is linear (``action_net``); SAC's is squashed by tanh (``mu``) and
    TD3's actor ends in tanh, so those get atanh(action). SAC's and TD3's last layer also has
    its weights scaled by 0.01, as SB3 initialises PPO's ``action_net`` (orthogonal, gain
    0.01): with their default init the mean moved by up to 0.09 from the bias on v2's
    81-entry observation, so the bias alone did not set it."""
    import torch

    a = torch.as_tensor(action, dtype=torch.float32)
    with torch.no_grad():
        if algo == "ppo":
            layer = model.policy.action_net
            layer.bias.copy_(a)
        elif algo == "sac":
            layer = model.policy.actor.mu
            if isinstance(layer, torch.nn.Sequential):  # gSDE: Linear then a Hardtanh clip
                layer = [m for m in layer if isinstance(m, torch.nn.Linear)][-1]
            layer.weight.mul_(0.01)
            layer.bias.copy_(torch.atanh(a))
        else:
            for actor in (model.policy.actor, model.policy.actor_target):
                last = [m for m in actor.mu if isinstance(m, torch.nn.Linear)][-1]
                last.weight.mul_(0.01)
                last.bias.copy_(torch.atanh(a))


# The observation statistics a warm start gives an entry the old model never saw, by the
# observation layout's field name (merge_env.observation.TAIL_GROUPS): (mean, std) at the
# physical scale of the field.
NEW_ENTRY_PRIORS: dict[str, tuple[float, float]] = {
    "actuator.force": (0.0, 3000.0),  # [N] applied F_l
    "actuator.steer": (0.0, 0.1),  # [rad] applied delta_f
    "friction.mu_hat": (1.0, 0.2),  # [-] the road-friction estimate
}


def _new_entry_priors(n_old: int, n_new: int, path: str) -> tuple[np.ndarray, np.ndarray]:
    """(mean, var) for observation entries n_old .. n_new - 1, named by the layout of an
    n_new-entry observation: they must be tail fields the old observation lacked."""
    from merge_env.observation import ObservationLayout

    layout = ObservationLayout.from_size(n_new)
    names = [f[0] for f in layout.tail_fields()]
    first = n_old - layout.tail_start
    if not 0 <= first <= len(names):
        raise ValueError(f"init_from {path!r}: {n_old} observation entries do not end where "
                         f"this env's tail fields {names} begin (entry {layout.tail_start})")
    new = names[first:]
    missing = [n for n in new if n not in NEW_ENTRY_PRIORS]
    if missing:
        raise ValueError(f"init_from {path!r}: no prior for the new observation fields {missing}")
    mean = np.array([NEW_ENTRY_PRIORS[n][0] for n in new], dtype=np.float64)
    std = np.array([NEW_ENTRY_PRIORS[n][1] for n in new], dtype=np.float64)
    return mean, std ** 2


def warm_start(model: Any, vec_normalize: Any, path: str, algo: str) -> dict[str, Any]:
    """Start ``model`` from the exported model at ``path`` (the same algorithm and network):
    every weight copied; a first layer that now sees more inputs (v1's observation grew from
    62 to 65 entries, docs/observation-v1.md) gets the old columns and zeros for the new ones,
    so the new agent acts exactly as the old one until training moves them. The observation
    statistics of ``vec_normalize`` start from the old model's ``normalize.json`` for the old
    entries, and from the physical scale of the new ones (``NEW_ENTRY_PRIORS``, by their field
    names in the observation layout: force 0 ± 3 kN, steering 0 ± 0.1 rad, μ̂ 1 ± 0.2); the
    running count is capped at 10⁵ steps so the new entries' statistics adapt within the
    first 100 k steps. Returns what was copied, for the run's log."""
    import json

    import torch

    from merge_agents.rl import algo_class, normalization_path

    src = algo_class(algo).load(path, device="cpu")
    stats = json.loads(normalization_path(path).read_text(encoding="utf-8"))
    old, new = src.policy.state_dict(), model.policy.state_dict()
    widened = []
    for key, dst in new.items():
        if key not in old:
            raise ValueError(f"init_from {path!r}: its network has no {key!r}")
        w = old[key]
        if w.shape == dst.shape:
            new[key] = w.clone()
        elif (w.ndim == 2 and w.shape[0] == dst.shape[0] and w.shape[1] < dst.shape[1]):
            grown = torch.zeros_like(dst)
            grown[:, :w.shape[1]] = w
            new[key] = grown
            widened.append(key)
        else:
            raise ValueError(f"init_from {path!r}: {key} is {tuple(w.shape)}, this network's "
                             f"is {tuple(dst.shape)} (same net_arch needed)")
    model.policy.load_state_dict(new)
    rms = vec_normalize.obs_rms
    n_old = len(stats["mean"])
    n_new = rms.mean.shape[0]
    if n_old > n_new:
        raise ValueError(f"init_from {path!r}: {n_old} observation entries, this env has {n_new}")
    prior_mean, prior_var = _new_entry_priors(n_old, n_new, path)
    rms.mean[:] = np.concatenate([np.asarray(stats["mean"], dtype=np.float64), prior_mean])
    rms.var[:] = np.concatenate([np.asarray(stats["var"], dtype=np.float64), prior_var])
    rms.count = float(min(float(stats["count"]), 1e5))
    return {"init_from": path, "widened": widened, "inputs": [n_old, n_new],
            "source_steps": stats.get("num_timesteps")}
