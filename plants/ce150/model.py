"""The :class:`~smric_plants.base.Plant` record of the CE 150 helicopter."""

from __future__ import annotations

import math

from smric_plants.base import Plant, PlantCore
from smric_plants.ce150.dynamics import (TRIG_FUNCS, constrain_core, hover_state, measure_core, rhs_core, rhs_given,
                                   stop_flags, trig_args)
from smric_plants.ce150.params import NOMINAL, Params
from smric_cli.kernels import TrigSplit
from smric_cli.kernels.jit import as_python

STATES = ("theta", "theta_dot", "psi", "psi_dot", "omega1_lag", "omega1", "omega2_lag", "omega2",
          "reaction_lag")

#: Hover at 90 deg at rest: the motors spun up to the hover input, the reaction filter settled.
#: Evaluated as Python: compiling the hover at import cost every CE 150 process about 1 s.
X0 = tuple(float(v) for v in as_python(hover_state)(math.pi / 2, NOMINAL))

PLANT = Plant(
    name="ce150",
    description="Humusoft CE 150 helicopter, eqs. (63)-(70), motor lags, reaction torque, stops",
    states=STATES,
    inputs=("u1", "u2", "u3"),
    outputs=("theta", "psi"),
    disturbances=("w_theta", "w_psi", "w_g"),
    # The ideal sensor's layout equals the encoders' (positions, then rates).
    measurements=("theta", "psi", "theta_dot", "psi_dot"),
    params=dict(NOMINAL._asdict()),
    x0=X0,
    u_min=(-1.0, -1.0, -1.0),
    u_max=(1.0, 1.0, 1.0),
    output_index=(0, 2),
    safe_output=(0.0, 0.0, 0.0),
    core=PlantCore(rhs=rhs_core, measure=measure_core,
                   trig=TrigSplit(args=trig_args, funcs=TRIG_FUNCS, given=rhs_given),
                   constrain=constrain_core, flags=stop_flags),
    # Incremental encoders on the two axes are the only sensors (4096 counts/rev).
    sensed=(0, 2),
    sensor={"kind": "encoders", "counts_per_rev": 4096},
    param_type=Params,
    # References stay 5 deg inside the mechanical stops (45/135 deg, +-130 deg).
    output_limits=((NOMINAL.theta_min + math.radians(5.0), NOMINAL.theta_max - math.radians(5.0)),
                   (-NOMINAL.psi_max + math.radians(5.0), NOMINAL.psi_max - math.radians(5.0))),
    units={"theta": "rad", "theta_dot": "rad/s", "psi": "rad", "psi_dot": "rad/s", "omega1_lag": "MU",
           "omega1": "MU", "omega2_lag": "MU", "omega2": "MU", "reaction_lag": "MU", "u1": "MU", "u2": "MU",
           "u3": "MU", "w_theta": "Nm", "w_psi": "Nm", "w_g": "1", "theta_counts": "count", "psi_counts": "count"},
)

__all__ = ["PLANT", "STATES", "X0"]
