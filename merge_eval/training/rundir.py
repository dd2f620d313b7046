"""One run's directory: its log, command records, evaluation CSV, checkpoints, and the export
of a model with its observation normalisation and resolved config.

    RUN/config.yaml           resolved configuration (every default filled in)
    RUN/command-K.json        argv, cwd, git commit, versions, start time (one per session)
    RUN/checkpoints/step_N/   model.zip, vecnormalize.pkl (+ replay_buffer.pkl for off-policy)
    RUN/checkpoints/latest.json   pointer to the newest complete checkpoint (atomic)
    RUN/eval.csv              evaluation callback: success, collision rate, min_eta, ...
    RUN/logs/session_K/       SB3 logger: progress.csv and TensorBoard events
    RUN/train.log             one line per log interval, with steps_per_s
    RUN/best/, RUN/final/     model.zip + normalize.json (observation normalisation)
    RUN/summary.json          totals of the run (atomic)
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from merge_agents.rl import normalize_stats
from merge_eval.io import write_json_atomic, write_text_atomic
from merge_eval.training.config import OFF_POLICY, TrainConfig, _one_of, config_to_dict
from merge_eval.training.validation import validate_candidates

REPO_ROOT = Path(__file__).resolve().parents[2]


class TrainLog:
    """train.log lines (to the file and stdout)."""

    def __init__(self, path: Path, quiet: bool = False) -> None:
        self.path, self.quiet = path, quiet

    def __call__(self, msg: str) -> None:
        line = f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {msg}"
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
        if not self.quiet:
            print(line, flush=True)


# --------------------------------------------------------------------------- command records


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=REPO_ROOT, timeout=5)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def command_record(argv: list[str] | None, resumed_from: int | None) -> dict[str, Any]:
    """What ``command-K.json`` holds: how and with what this session was started."""
    import gymnasium
    import stable_baselines3
    import torch

    return {
        "argv": list(argv) if argv is not None else list(sys.argv),
        "cwd": os.getcwd(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "git_commit": _git_commit(),
        "resumed_from_step": resumed_from,
        "python": platform.python_version(),
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "host_cpus": os.cpu_count(),
    }


# --------------------------------------------------------------------------- eval.csv


def write_eval_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        return
    buf = io.StringIO()
    # The union of the rows' columns, in order: a run resumed from an older eval.csv (fewer
    # columns) gains the new ones with empty cells in its old rows.
    fields = list(dict.fromkeys(k for r in rows for k in r))
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    write_text_atomic(path, buf.getvalue())


def read_eval_csv(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    with open(path, encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            rows.append({k: (float(v) if v not in ("", None) else None) for k, v in r.items()})
    for r in rows:
        r["step"] = int(r["step"])
    return rows


# --------------------------------------------------------------------------- normalisation


def vec_normalize_of(model: Any) -> Any:
    vn = model.get_vec_normalize_env()
    if vn is None:
        raise RuntimeError("the model's env has no VecNormalize wrapper")
    return vn


# --------------------------------------------------------------------------- models on disk


def save_policy_dir(model: Any, cfg: TrainConfig, directory: Path,
                    extra: dict[str, Any] | None = None) -> Path:
    """model.zip + normalize.json (+ vecnormalize.pkl) in ``directory``, replaced atomically."""
    directory = Path(directory)
    tmp = directory.with_name(f".{directory.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(str(tmp / "model.zip"))
    vn = vec_normalize_of(model)
    vn.save(str(tmp / "vecnormalize.pkl"))
    meta = {"algo": cfg.algo, "num_timesteps": int(model.num_timesteps),
            "env": config_to_dict(cfg.env), **normalize_stats(vn), **(extra or {})}
    write_json_atomic(tmp / "normalize.json", meta)
    old = directory.with_name(f".{directory.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if directory.exists():
        directory.rename(old)
    tmp.rename(directory)
    shutil.rmtree(old, ignore_errors=True)
    return directory


def save_checkpoint(model: Any, cfg: TrainConfig, run_dir: Path,
                    eval_rows: list[dict[str, Any]], best_score: float,
                    log: Any = None) -> Path:
    """RUN/checkpoints/step_N/ (model, VecNormalize, replay buffer), then latest.json."""
    ckdir = run_dir / "checkpoints"
    n = int(model.num_timesteps)
    final = ckdir / f"step_{n:010d}"
    tmp = ckdir / f".step_{n:010d}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    t = time.perf_counter()
    model.save(str(tmp / "model.zip"))
    vec_normalize_of(model).save(str(tmp / "vecnormalize.pkl"))
    if cfg.algo in OFF_POLICY:
        model.save_replay_buffer(str(tmp / "replay_buffer.pkl"))
    write_json_atomic(tmp / "state.json", {"num_timesteps": n, "best_score": best_score,
                                           "eval_rows": len(eval_rows)})
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    # fsync the directory so the rename survives a crash before latest.json points to it
    fd = os.open(ckdir, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    write_json_atomic(ckdir / "latest.json", {"num_timesteps": n, "path": final.name,
                                              "best_score": best_score})
    for old in sorted(ckdir.glob("step_*"))[:-cfg.keep_checkpoints]:
        shutil.rmtree(old, ignore_errors=True)
    if log is not None:
        log(f"step {n} checkpoint {final.name} [{time.perf_counter() - t:.1f}s]")
    return final


def latest_checkpoint(run_dir: Path) -> tuple[Path, dict[str, Any]] | None:
    """The newest complete checkpoint named by ``latest.json`` and its metadata, or None."""
    ptr = run_dir / "checkpoints" / "latest.json"
    if not ptr.exists():
        return None
    meta = json.loads(ptr.read_text(encoding="utf-8"))
    path = run_dir / "checkpoints" / meta["path"]
    if not (path / "model.zip").exists():
        raise ValueError(f"checkpoint {path} named by {ptr} is missing its model.zip")
    return path, meta


def export_policy(run_dir: str | Path, dest: str | Path, which: str = "best") -> Path:
    """Copy RUN/<which>/ to ``dest`` (``models/ppo.zip``) with ``<stem>.normalize.json`` and
    ``<stem>.config.yaml`` (the resolved config and commands) beside it. ``which`` is
    ``best``, ``final`` or ``validate`` (the better of the two on validation seeds, see
    :func:`merge_eval.training.validation.validate_candidates`; the scores go to
    ``<stem>.validation.json``)."""
    run_dir, dest = Path(run_dir), Path(dest)
    _one_of("which", which, ("best", "final", "validate"))
    if dest.suffix != ".zip":
        raise ValueError(f"export path must end in .zip, got {str(dest)!r}")
    if which == "validate":
        val = validate_candidates(run_dir)
        write_json_atomic(dest.with_suffix(".validation.json"), val)
        which = val["chosen"]
    src = run_dir / which
    if not (src / "model.zip").exists():
        if which == "best" and (run_dir / "final" / "model.zip").exists():
            src = run_dir / "final"
        else:
            raise ValueError(f"no {which} model in {run_dir} (expected {src / 'model.zip'})")
    dest.parent.mkdir(parents=True, exist_ok=True)
    stem = dest.with_suffix("")
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.copyfile(src / "model.zip", tmp)
    os.replace(tmp, dest)
    meta = json.loads((src / "normalize.json").read_text(encoding="utf-8"))
    meta["source"] = {"run_dir": str(run_dir), "which": src.name}
    write_json_atomic(f"{stem}.normalize.json", meta)
    text = (run_dir / "config.yaml").read_text(encoding="utf-8")
    commands = []
    for p in sorted(run_dir.glob("command*.json")):
        commands.append(json.loads(p.read_text(encoding="utf-8")))
    header = (f"# Resolved training config of {dest.name} (from {run_dir}/{src.name}, "
              f"step {meta.get('num_timesteps')}).\n")
    body = text + yaml.safe_dump({"commands": commands}, sort_keys=False)
    write_text_atomic(f"{stem}.config.yaml", header + body)
    return dest
