"""Which fail-safe to execute, and what to do when none is verified (docs/safety-core.md).

One rule for every policy that falls back on the verifier (the shield, the rule baseline, the
MPC's decision layer):

* **committed** (the ego has entered the conflict zone on a verified *clear*): *clear* while
  it is verified; else *stop* if that is verified again (a target sensed late), which
  uncommits;
* **not committed**: the ``prefer``-red fail-safe if it is verified, else the other one;
  choosing *clear* commits;
* **neither verified**: the way out that is left. *stop* if the car can still stop before road
  gamma's lane (:meth:`FailSafeVerifier.can_stop`: a car standing short of the lane is hit by
  nobody, since targets keep to road gamma), else *clear* (it commits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from merge_env.safety.verifier import FailSafeVerifier, TargetSet, Verdict
from merge_env.validation import one_of

MODES = ("stop", "clear")


@dataclass(frozen=True)
class FailSafeChoice:
    """The chosen fail-safe: its mode, normalised action, whether it was verified, whether the
    ego is committed after it, and the verdict it was chosen from."""

    mode: str
    action: np.ndarray
    verified: bool
    committed: bool
    verdict: Verdict


def choose_failsafe(verifier: FailSafeVerifier, ego: np.ndarray, applied: np.ndarray | None,
                    targets: TargetSet, mu_hat: float, committed: bool,
                    prefer: str = "stop") -> FailSafeChoice:
    """The fail-safe to execute from ``ego`` (the module docstring's rule)."""
    one_of("prefer", prefer, MODES)
    v = verifier.verify(ego, applied, targets, mu_hat, need="both")

    def pick(mode: str, verified: bool) -> FailSafeChoice:
        action = v.stop_action if mode == "stop" else v.clear_action
        return FailSafeChoice(mode, np.asarray(action, dtype=np.float64), verified,
                              mode == "clear", v)

    if committed:
        if v.clear_safe:
            return pick("clear", True)
        if v.stop_safe:
            return pick("stop", True)
    else:
        first, second = (("stop", "clear") if prefer == "stop" else ("clear", "stop"))
        for mode in (first, second):
            if (v.stop_safe if mode == "stop" else v.clear_safe):
                return pick(mode, True)
    return pick("stop" if verifier.can_stop(ego, applied, mu_hat) else "clear", False)


__all__ = ["MODES", "FailSafeChoice", "choose_failsafe"]
