"""Training RL agents (PPO, SAC, TD3) on a merge_env env with stable-baselines3.

One job per module (docs/rl-training.md, "Code layout"):

* :mod:`.config`: ``TrainConfig`` and its sections, YAML loading, validation;
* :mod:`.envs`: the env factory, the curriculum wrapper, the vec-env / VecNormalize stack;
* :mod:`.models`: building PPO/SAC/TD3 (schedules, activations, the initial action);
* :mod:`.validation`: scoring a policy through the evaluation module's runner and summary;
* :mod:`.callbacks`: ``TrainingCallback``, the stable-baselines3 callback (evaluation,
  checkpoints, eval.csv, TensorBoard, budget);
* :mod:`.rundir`: the run directory, checkpoints, the export of model + normalisation + config;
* :mod:`.loop`: :func:`train` (new or resumed runs); :mod:`.throughput`: the benchmark.

This package re-exports the public names, so ``from merge_eval.training import train`` works.
Importing it does not import stable-baselines3 or torch (the callback module does, when a
run starts).
"""

from merge_agents.rl import ALGOS, algo_class, normalize_stats
from merge_eval.training.config import (
    ACTIVATIONS,
    DEFAULT_ENV_ID,
    HYPERPARAMETERS,
    OFF_POLICY,
    CurriculumConfig,
    EnvSection,
    EvalConfig,
    NormalizeConfig,
    OffPolicyHyperparameters,
    PPOHyperparameters,
    TrainConfig,
    config_to_dict,
    dump_config,
    load_run_config,
    load_train_config,
    train_config_from_dict,
)
from merge_eval.training.envs import CurriculumWrapper, make_env_fn, make_vec_env, wrap_normalize
from merge_eval.training.loop import train
from merge_eval.training.models import (
    activation,
    build_model,
    schedule,
    set_initial_action,
)
from merge_eval.training.rundir import (
    TrainLog,
    export_policy,
    latest_checkpoint,
    save_checkpoint,
    save_policy_dir,
    vec_normalize_of,
)
from merge_eval.training.throughput import benchmark_throughput
from merge_eval.training.validation import (
    VALIDATION_SEED_START,
    evaluate_suite,
    headline,
    selection_score,
    validate_candidates,
)

__all__ = [
    "ACTIVATIONS", "ALGOS", "DEFAULT_ENV_ID", "HYPERPARAMETERS", "OFF_POLICY",
    "VALIDATION_SEED_START", "CurriculumConfig", "CurriculumWrapper", "EnvSection", "EvalConfig",
    "NormalizeConfig", "OffPolicyHyperparameters", "PPOHyperparameters", "TrainConfig",
    "TrainLog", "activation", "algo_class", "benchmark_throughput", "build_model",
    "config_to_dict", "dump_config", "evaluate_suite", "export_policy", "headline",
    "latest_checkpoint", "load_run_config", "load_train_config", "make_env_fn", "make_vec_env",
    "normalize_stats", "save_checkpoint", "save_policy_dir", "schedule", "selection_score",
    "set_initial_action", "train", "train_config_from_dict", "validate_candidates",
    "vec_normalize_of", "wrap_normalize",
]
