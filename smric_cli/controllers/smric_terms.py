"""The SMRIC control (46)-(49) as compiled scalar terms, one axis at a time: what every sliding-mode law here is made of.

For the integral surface (73) ``sigma_i = e_i' + Lambda_i e_i + Gamma_i s_i`` (``J_edot = J_y_q = I``,
diagonal ``Lambda``, ``Gamma``), the control of Section III, eqs. (46)-(49), splits by axis::

    tau_i = tau_eq_i + tau_nom_i + tau_dis_hat_i + tau_v_i
    tau_eq_i      = alpha_i (y_ref_i'' - Gamma_i e_i - Lambda_i e_i')            (47)
    tau_dis_hat_i = -alpha_i / (1 - k1) (eta1 * sigma)_i                          (48)
    tau_v_i       = -alpha_i / (1 - k2) eta2_i switch(sigma_i)                    (49)

with ``alpha = a_n (J_edot J_y_q)^-1`` diagonal.  ``(eta1 * sigma)_i`` is whatever the law's RIC
filter gives (a static gain, the lead (76) as difference equations, or a full matrix as (25) of the
example writes it); ``tau_nom`` is the known part of the dynamics that (26) lets ``tau_eq`` carry.

Users: :mod:`smric_cli.controllers.example` (``ismc``, ``ric-ismc``: Remark 1, ``a_n = I``,
``tau_nom = -b(x)``) and :mod:`smric_cli.controllers.ce150` (``smric``, ``ric-ismc``,
``ndob-ismc``).  The general numpy framework (:mod:`smric_cli.controllers.framework`: any Jacobians,
any filter) is the reference these are tested against (``tests/test_framework.py``).
"""

from __future__ import annotations

from smric_cli.controllers.switching import switch
from smric_cli.kernels import inline


@inline
def integral_sigma(e_dot: float, e: float, s: float, lam: float, gam: float) -> float:
    """Sliding variable of the integral surface (73) on one axis: ``e' + Lambda e + Gamma int e``."""
    return e_dot + lam * e + gam * s


@inline
def tau_eq(alpha: float, yref_dd: float, e: float, e_dot: float, lam: float, gam: float) -> float:
    """Equivalent control (47) on one axis: ``alpha (y_ref'' - Gamma e - Lambda e')``."""
    return alpha * (yref_dd - gam * e - lam * e_dot)


@inline
def tau_dis_hat(alpha: float, eta1_sigma: float, k1: float) -> float:
    """RIC disturbance compensation (48) on one axis: ``-alpha/(1 - k1) (eta1 * sigma)``."""
    return -alpha / (1.0 - k1) * eta1_sigma


@inline
def tau_v(alpha: float, eta2: float, sigma: float, kind: int, phi: float, k2: float) -> float:
    """Switching term (49) on one axis: ``-alpha/(1 - k2) eta2 switch(sigma)``."""
    return -alpha / (1.0 - k2) * eta2 * switch(sigma, kind, phi)
