"""The cost's parameters as one named record, and the form the compiled kernels read.

:class:`CostParams` is a ``typing.NamedTuple`` of floats and two flags, every field with its
unit: the one definition of what the cost (14) depends on besides the problem's data, built
in one place, :meth:`CostParams.build`, from the :class:`merge_agents.mpc.config.MPCConfig`
(weights, bounds, safe-region settings), the road (:class:`merge_env.road_map.RoadMap` with
merge_env.geometry: comfort acceleration, speed limit, the turn's curvatures and speed caps)
and the car (mass, steering rate, braking).

The kernels (agents/mpc/cost.py, objective.py) read it by field name, ``cp.w_dist``, from its
compiled form :meth:`CostParams.record`: a numpy structured record with the same fields
(:data:`RECORD_DTYPE`), which numba types field by field and passes by reference. (Passed as
the NamedTuple itself, numba copies all 42 fields into every non-inlined kernel call: 7-11 %
more CPU time per objective evaluation, measured; docs/mpc-params.md.) Every field is read by
a kernel (tests/test_mpc_model.py holds that).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from merge_agents.mpc.config import MPCConfig
from merge_env import geometry as geo
from merge_env.dynamics import G, VehicleParams
from merge_env.road_map import RoadMap


class CostParams(NamedTuple):
    """What the cost (14) of one solve depends on besides the problem's data. Units as in
    MPCConfig; the paper's symbols in brackets."""

    # Effort (15), on the block inputs.
    w_force: float  # [w1] on (F_lf / 1 kN)^2
    w_steer: float  # [w2] on delta^2 or on its change
    steer_change: bool  # True: w2 weighs the change of delta (the text), False: delta (printed)
    # Soft input bounds (ours): a = 2 F / m against [min, max], its change against j_max T_i,
    # delta's change against the actuator's rate T_i (T_0 the control period, then a block).
    w_lon_accel: float
    lon_accel_min: float  # [m/s^2]
    lon_accel_max: float  # [m/s^2]
    w_lon_jerk: float
    lon_jerk_max: float  # [m/s^3]
    w_steer_rate: float
    steer_rate: float  # [rad/s] the car's steering rate; 0: instantaneous (no term)
    mass: float  # [kg] the car's
    block_time: float  # [s] one block, r T
    control_period: float  # [s] from the last applied command to the first block
    # Following (16) and performance (17)-(18), and our soft comfort and speed-limit terms.
    w_dist: float  # [w3] on D^2
    w_curv: float  # [w4] on (k_v - k_ref)^2
    w_speed: float  # [w5] on (|v| - v_cap)^2
    w_comfort: float  # on max(0, |omega| |v| - alpha)^2
    w_overspeed: float  # on max(0, |v| - v_limit)^2
    curvature_speed_eps: float  # [m/s] regularises k_v = omega / |v| near a standstill
    comfort_accel: float  # [m/s^2] alpha, the road's
    speed_limit: float  # [m/s] v_limit, the road's
    approach_decel: float  # [m/s^2] preview of the turn's entry cap on road zeta; 0: off
    entry_v_cap: float  # [m/s] v_cap at C1, eq (17) with k_c(t = 0)
    exit_v_cap: float  # [m/s] v_cap at C2, eq (17) with k_c(t = pi/2)
    exit_cap_blend: float  # [m] the cap's rise to the limit after C2; 0: the printed step
    curvature_blend: float  # [m] easement of k_c around C1 and C2; 0: the printed steps
    entry_curvature: float  # [1/m] k_c just after C1 (the blend's target on road zeta)
    exit_curvature: float  # [1/m] k_c just before C2 (the blend's target on road gamma)
    # Collision (23) with barrier (22) h(eta) = P / ((eta - c)^5 + d (eta - c) + c^5 + d c).
    w_col: float  # [w6]
    barrier_p: float  # [P]
    barrier_c: float  # [c]
    barrier_d: float  # [d]
    # The safe region (merge_env.safety.safe_axes) and its braking-space reading.
    target_half_length: float  # [m]
    target_half_width: float  # [m]
    ego_half_length: float  # [m]
    lateral_braking_space: float  # [m] d_bc
    reaction_time: float  # [s] t_r
    ego_max_decel: float  # [m/s^2] a_e,max
    target_max_decel: float  # [m/s^2] a_t,max
    directional: bool  # True: RSS-style d_bl of whoever brakes; False: the paper's symmetric
    braking_switch_width: float  # [m] logistic switch between the two sides (directional)
    braking_corner_width: float  # [m] rounding of the braking space's max(0, .) corner

    @classmethod
    def build(cls, config: MPCConfig, road_map: RoadMap,
              vehicle: VehicleParams | None = None, mu_hat: float | None = None
              ) -> CostParams:
        """The parameters of ``config`` on ``road_map`` for ``vehicle`` (default: the env's
        default car). Every value is cast to float (or bool), so that numba compiles the
        kernels for one type whatever the YAML held.

        ``mu_hat`` (v1's friction estimate) makes the friction-dependent fields follow the
        road: the braking space's a_e is the car's 2 |F_min| / m at most mu_hat g (an explicit
        ``ego_max_decel`` is kept), and v_cap's alpha and the approach preview are at most
        ``friction_share`` mu_hat g. None: the vehicle's own mu, the road's alpha."""
        cfg, rm = config, road_map
        veh = vehicle or VehicleParams()
        f = float
        alpha, approach = rm.comfort_accel, cfg.approach_decel
        if mu_hat is not None:
            veh = dataclasses.replace(veh, mu=mu_hat)
            alpha = min(alpha, cfg.friction_share * mu_hat * G)
            approach = min(approach, cfg.friction_share * mu_hat * G)
        return cls(
            w_force=f(cfg.w_force), w_steer=f(cfg.w_steer),
            steer_change=cfg.steer_cost == "change",
            w_lon_accel=f(cfg.w_lon_accel), lon_accel_min=f(cfg.lon_accel_min),
            lon_accel_max=f(cfg.lon_accel_max),
            w_lon_jerk=f(cfg.w_lon_jerk), lon_jerk_max=f(cfg.lon_jerk_max),
            w_steer_rate=f(cfg.w_steer_rate), steer_rate=f(veh.steer_rate or 0.0),
            mass=f(veh.mass), block_time=f(cfg.block_length * cfg.dt),
            control_period=f(cfg.control_period),
            w_dist=f(cfg.w_dist), w_curv=f(cfg.w_curv), w_speed=f(cfg.w_speed),
            w_comfort=f(cfg.w_comfort), w_overspeed=f(cfg.w_overspeed),
            curvature_speed_eps=f(cfg.curvature_speed_eps),
            comfort_accel=f(alpha), speed_limit=f(rm.speed_limit),
            approach_decel=f(approach),
            entry_v_cap=f(geo.entry_v_cap(alpha, rm.speed_limit)),
            exit_v_cap=f(geo.v_cap(geo.arc_curvature(geo.HALF_PI), geo.REGION_TURN,
                                   alpha, rm.speed_limit)),
            exit_cap_blend=f(cfg.exit_cap_blend), curvature_blend=f(cfg.curvature_blend),
            entry_curvature=f(geo.arc_curvature(0.0)),
            exit_curvature=f(geo.arc_curvature(geo.HALF_PI)),
            w_col=f(cfg.w_col), barrier_p=f(cfg.barrier_p), barrier_c=f(cfg.barrier_c),
            barrier_d=f(cfg.barrier_d),
            target_half_length=f(cfg.target_half_length),
            target_half_width=f(cfg.target_half_width),
            ego_half_length=f(cfg.ego_half_length),
            lateral_braking_space=f(cfg.lateral_braking_space),
            reaction_time=f(cfg.reaction_time),
            ego_max_decel=f(veh.max_decel if cfg.ego_max_decel is None
                            else cfg.ego_max_decel),
            target_max_decel=f(cfg.target_max_decel),
            directional=cfg.braking_space == "directional",
            braking_switch_width=f(cfg.braking_switch_width),
            braking_corner_width=f(cfg.braking_corner_width),
        )

    def record(self) -> np.ndarray:
        """The compiled form: a read-only (1,) structured array of :data:`RECORD_DTYPE`;
        the kernels take its element, ``record()[0]`` (a :data:`CostRecord`)."""
        rec = np.empty(1, dtype=RECORD_DTYPE)
        for name, value in zip(self._fields, self, strict=True):
            rec[name] = value
        rec.flags.writeable = False
        return rec


FLAGS = ("steer_change", "directional")  # the bool fields; the others are float64
# Aligned, so that no float64 straddles the padding after a flag.
RECORD_DTYPE = np.dtype([(f, np.bool_ if f in FLAGS else np.float64)
                         for f in CostParams._fields], align=True)
CostRecord = np.void  # one element of CostParams.record(): what every cost kernel's ``cp`` is
