"""The :class:`~plants.base.Plant` record of the CE 150 helicopter."""

from __future__ import annotations

from plants.base import Plant, PlantCore
from plants.ce150.dynamics import (TRIG_FUNCS, constrain, constrain_core, constrain_core_packed, hover_state,
                                   measure, measure_core_packed, rhs, rhs_core_packed, rhs_given_packed,
                                   trig_args_packed)
from plants.ce150.params import NOMINAL
from smric_cli.kernels import TrigSplit

STATES = ("theta", "theta_dot", "psi", "psi_dot", "omega1_lag", "omega1", "omega2_lag", "omega2",
          "reaction_lag")

#: Hover at 90 deg at rest, motors spun up to the hover input and the reaction filter settled.
X0 = tuple(float(v) for v in hover_state(1.5707963267948966, NOMINAL))

PLANT = Plant(
    name="ce150",
    description="Humusoft CE 150 helicopter, eqs. (63)-(70), motor lags, reaction torque, stops",
    states=STATES,
    inputs=("u1", "u2", "u3"),
    outputs=("theta", "psi"),
    disturbances=("w_theta", "w_psi", "w_g"),
    # The encoders are the only sensors; the sensor model quantises these positions.
    measurements=("theta", "psi"),
    params=dict(NOMINAL._asdict()),
    rhs=rhs,
    measure=measure,
    x0=X0,
    u_min=(-1.0, -1.0, -1.0),
    u_max=(1.0, 1.0, 1.0),
    output_index=(0, 2),
    safe_output=(0.0, 0.0, 0.0),
    core=PlantCore(rhs=rhs_core_packed, measure=measure_core_packed,
                   trig=TrigSplit(args=trig_args_packed, funcs=TRIG_FUNCS, given=rhs_given_packed)),
)

__all__ = ["PLANT", "STATES", "X0", "constrain", "constrain_core", "constrain_core_packed"]
