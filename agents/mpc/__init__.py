"""The paper's move-blocking nonlinear MPC (Huang & Panagou, ACC 2017, Sec. III)."""

from agents.mpc.config import MPCConfig, load_mpc_config
from agents.mpc.policy import LastSolve, MPCPolicy

__all__ = ["LastSolve", "MPCConfig", "MPCPolicy", "load_mpc_config"]
