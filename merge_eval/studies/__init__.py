"""Studies built on the evaluation: robustness conditions, MPC sweeps, the paper check, the
merge-window bound and the demo. Each is a ``merge-env`` subcommand (merge_eval.cli.commands)."""
