"""Sliding-mode laws for the CE 150 helicopter (paper Sections IV-V; design: ``docs/ce150-design.md``).

All three share the structure of (75) through the SMRIC terms (46)-(49), axis by axis
(``i = 1`` elevation ``theta``, ``i = 2`` azimuth ``psi``), on the measurement
``m = (theta, psi, theta', psi')`` of the encoders and their differentiators (no true velocity,
no motor speed is read) and the reference ``ref = (r, r', r'')`` (then the same ``preview`` s ahead,
read only by the tail's feed-forward)::

    e_i = y_i - r_i,  e_i' = v_i - r_i',  s_i = sum e_i dt
    sigma_i = e_i' + Lambda_i e_i + Gamma_i s_i                                   (73)
    alpha = diag(a_theta, I_psi sin theta)                        (nominal; J_y_q = J_edot = I)
    tau_eq_i  = alpha_i (r_i'' - Lambda_i e_i' - Gamma_i e_i)                      (47)
    tau_dis_hat_i = -alpha_i (eta1 * sigma)_i                                      (48), k1 = 0
    tau_v_i   = -alpha_i eta2_i switch(sigma_i; phi_i)                             (49), k2 = 0
    tau_i     = tau_eq_i + tau_nom_i + tau_dis_hat_i + tau_v_i

and differ only in ``tau_dis_hat``:

* ``smric`` (I-SMRIC, (76)): the phase-lead RIC, ``eta1 = K(s)/(a s)`` with
  ``K = K_L (T_L s + 1)/(kappa T_L s + 1)``, ``K_L = a/(3 T^2)``, ``T_L = 3T``, ``kappa = 1/3``, i.e.
  ``eta1(s) = (3 T s + 1) / (3 T^2 s (T s + 1))``; as difference equations (exact for a held
  ``sigma``): ``I += dt sigma``, ``L += (1 - exp(-dt/T)) (I - L)``, ``eta1 * sigma = (3 I - 2 L)/(3 T^2)``;
* ``ric-ismc``: the first-order Q filter, ``eta1 = 1/T_Q`` (static), so that the
  disturbance-to-estimate transfer is ``1/(T_Q s + 1)``;
* ``ndob-ismc``: a nonlinear disturbance observer on each axis's acceleration,
  ``d_hat = z + L v``, ``z' = -L z - L (L v + (tau_act_hat - tau_nom)/alpha)`` with the actuator
  torque ``tau_act_hat`` from the actuator observer (below), and ``tau_dis_hat = -alpha d_hat``.

Options (typed; each departure from print is one of them, see ``docs/ce150-design.md`` §3):

* ``nominal`` (bool): ``tau_nom`` = the nominal viscous friction, gravity, gyroscopic and
  centrifugal torques on the elevation, and viscous friction plus the reaction torque on the
  azimuth (26) - the printed design leaves them all to the RIC;
* ``lag_compensation`` (bool): the motor lags ``1/(T s + 1)^2`` are inverted through the actuator
  observer so that the motor follows ``1/(T_c s + 1)^2`` (a lead as state feedback on the estimated
  motor states); off, the desired rotor speed is commanded directly, as printed;
* ``switching``: ``"sgn"`` (print) or ``"sat"``/``"tanh"`` with the boundary layer ``phi_i``;
* ``bumpless`` (bool): the estimator starts holding the torque of the starting pose (with the
  printed design gravity is larger than ``a_theta eta2``, and a cold start drops the helicopter);
* ``anti_windup`` (bool): conditional integration - the surface integral and the lead RIC's
  integrator of an axis hold while its applied command sits on the limit that sigma pushes it to
  (tried for the tail, no gain on the bar: off in the shipped config).

Tail-motor gains that depart from print (all inactive without ``lag_compensation``):

* ``tc_tail_ff`` (two-degree-of-freedom tail command): the reference's own azimuth torque
  ``I_psi sin(theta_ref) psi_ref'' + B_psi psi_ref'`` is turned into a rotor-speed increment about the
  nominal hover and its lag is inverted to ``1/(T_cf s+1)^2`` on a virtual motor of its own
  (states ``m2_ff``, ``omega2_ff``), while the feedback's share (the observer's states minus the
  virtual ones, by superposition) is inverted to ``1/(T_c s+1)^2``.  The reference is noise free,
  so its path can be fast without the encoder noise that limits ``T_c``; ``tc_tail_ff = tc_tail``
  with ``preview = 0`` is exactly the single-path law;
* ``preview`` [s] (reference preview): the virtual motor is driven towards the speed increment of the
  reference ``preview`` seconds ahead (the second block of ``ref``,
  :attr:`~smric_cli.controllers.base.ControlLaw.preview`), so the tail starts a move before it is
  due and its lag, slowed to ``T_cf``, delivers the torque on time (about ``preview = 2 T_cf``);
  the feedback's share still subtracts the increment of the reference now.  A rig knows its
  reference programme ahead; no measurement enters this path.  Without a preview no command can
  follow the 1.5 s azimuth moves on the slowest tails (``docs/ce150-design.md`` §4, ``smric study ce150 limit``);
* ``T2_design``: the tail time constant the observer and both inverses are designed on (nominal);
* ``tail_order``: 2 inverts both lags of the feedback path, 1 the first only
  (``u = m + (T/T_c)(w_des - m)``; tried, loses azimuth tracking).

The actuator observer (always run; it needs only what the law knows) is the nominal motor and
reaction models driven by the *applied* command, discretised exactly for a held input: with
``e = exp(-dt/T)``, ``w <- u + (w - u) e + (m - u)(dt/T) e``, ``m <- u + (m - u) e``,
``z_r <- u1 + (z_r - u1) exp(-dt/T_pr)``.  The torque ``tau_i`` becomes a rotor speed through the
inverse rotor characteristic of the plant's own nominal model (:func:`smric_plants.ce150.dynamics.rotor_inverse`),
the main motor first; the reaction torque of this tick's ``u1`` is then added to the tail's torque.
"""

from __future__ import annotations

import enum
import math
from typing import Any, NamedTuple

from smric_plants.ce150.dynamics import SIN_FLOOR, hover_inputs, reaction_torque, rotor_inverse, rotor_torque
from smric_plants.ce150.params import NOMINAL, Params
from smric_cli.controllers.base import SWITCHING, ControllerSpec, ControlLaw, LawCore
from smric_cli.controllers.smric_terms import integral_sigma, tau_dis_hat, tau_eq, tau_v
from smric_cli.errors import ConfigError
from smric_cli.kernels import inline

Vec = tuple[float, ...]


class Estimator(enum.IntEnum):
    """Which disturbance estimate ``tau_dis_hat`` the law uses."""

    LEAD = 0    #: the phase-lead RIC (76): smric
    STATIC = 1  #: the first-order Q filter, eta1 = 1/T_Q: ric-ismc
    NDOB = 2    #: the nonlinear disturbance observer: ndob-ismc


class Record(NamedTuple):
    """What the cores read: gains per axis, typed options, the nominal model."""

    lam1: float    #: Lambda, elevation [1/s]
    lam2: float    #: Lambda, azimuth [1/s]
    gam1: float    #: Gamma, elevation [1/s^2]
    gam2: float    #: Gamma, azimuth [1/s^2]
    est1: float    #: estimator parameter, elevation: T [s] (lead), T_Q [s] (static) or L [1/s] (NDOB)
    est2: float    #: the same, azimuth
    eta2_1: float  #: switching gain, elevation [rad/s^2]
    eta2_2: float  #: switching gain, azimuth [rad/s^2]
    phi1: float    #: boundary layer, elevation [rad/s]
    phi2: float    #: boundary layer, azimuth [rad/s]
    tc1: float     #: compensated main-motor time constant T_c [s]
    tc2: float     #: compensated tail-motor time constant T_c [s]
    t2d: float     #: tail-motor time constant the observer and the inverse are designed on [s]
    tail_order: int  #: order of the tail lag inverse: 2 (full) or 1 (first lag only)
    tcf2: float    #: compensated time constant of the tail's reference feed-forward [s] (= tc2: one path)
    preview: float  #: how far ahead the feed-forward reads the reference [s] (0: the reference now)
    estimator: int  #: an :class:`Estimator`
    switching: int  #: a :class:`~smric_cli.controllers.base.Switching`
    nominal: bool
    lag_compensation: bool
    bumpless: bool
    anti_windup: bool  #: hold the integrals (surface and RIC) while the axis's motor is clipped against them
    n: Params      #: the nominal plant the law is designed on


#: Law states, in order.
STATES = ("int_e_theta", "int_e_psi", "est1_a", "est2_a", "est1_b", "est2_b",
          "m1_hat", "omega1_hat", "m2_hat", "omega2_hat", "zr_hat", "m2_ff", "omega2_ff")
#: Diagnostics: sigma, the disturbance estimates (torques [Nm]), V, and the desired rotor speeds.
DIAGNOSTICS = ("sigma1", "sigma2", "dhat1", "dhat2", "V", "omega1_des", "omega2_des", "u2_ff")


@inline
def _eta1_sigma(g: Record, axis_est: float, a: float, b: float, sigma: float) -> float:
    """``(eta1 * sigma)_i`` [rad/s^2] of the RIC laws from the axis's states ``a = I, b = L`` (before their update)."""
    if g.estimator == 0:  # lead: (3 I - 2 L)/(3 T^2)
        return (3.0 * a - 2.0 * b) / (3.0 * axis_est * axis_est)
    return sigma / axis_est  # static Q: sigma / T_Q


@inline
def _lag_command(w_des: float, m: float, w: float, T: float, tc: float, on: bool) -> float:
    """The motor command that makes the nominal lag ``1/(T s+1)^2`` act as ``1/(T_c s+1)^2`` (unsaturated)."""
    if not on:
        return w_des
    r = T / tc
    return 2.0 * m - w + r * r * (w_des - w - 2.0 * tc * (m - w) / T)


@inline
def _tail_ff(g: Record, ref: Vec, xc: Vec) -> tuple[float, float]:
    """The tail's reference feed-forward: its rotor-speed increment and the command that makes it.

    ``w_ff`` is the speed increment that adds the reference's torque ``I_psi sin(theta_ref) psi_ref''
    + B_psi psi_ref'`` to the nominal hover torque (smooth: no measurement in it), of the reference now;
    the command inverts the nominal lag, ``1/(T s+1)^2 -> 1/(T_cf s+1)^2``, on the increment of the
    reference ``preview`` s ahead (``ref``'s second block), on a virtual motor of its own (states
    ``m2_ff``, ``omega2_ff``, driven by this command alone).  With ``T_cf = T_c`` and no preview the
    split is exact superposition of the single lag compensation, i.e. the law without the split.
    """
    if (g.tcf2 == g.tc2 and g.preview == 0.0) or not g.lag_compensation:
        return 0.0, 0.0
    n = g.n
    hold = n.K_r * hover_inputs(math.pi / 2, n)[0]  # the nominal hover's tail torque, and its speed: once a tick
    w_hold = rotor_inverse(hold, n.a2, n.b2)
    wff = _tail_ff_speed(n, hold, w_hold, ref[0], ref[3], ref[5])
    wfp = _tail_ff_speed(n, hold, w_hold, ref[6], ref[9], ref[11])  # the reference `preview` s ahead
    return wff, _lag_command(wfp, xc[11], xc[12], g.t2d, g.tcf2, True)


@inline
def _tail_ff_speed(n: Params, hold: float, w_hold: float, theta_r: float, psi_r_d: float, psi_r_dd: float) -> float:
    """The tail-speed increment about the nominal hover (torque ``hold``, speed ``w_hold``) that adds the
    reference's own azimuth torque ``I_psi sin(theta_r) psi_r'' + B_psi psi_r'`` (nominal model)."""
    tff = n.I_psi * max(math.sin(theta_r), SIN_FLOOR) * psi_r_dd + n.B_psi * psi_r_d
    return rotor_inverse(hold + tff, n.a2, n.b2) - w_hold


@inline
def _known_torques(g: Record, m: Vec, w1: float) -> tuple[float, float]:
    """``tau_nom`` without the reaction torque: what the nominal model says the motors must also supply."""
    if not g.nominal:
        return 0.0, 0.0
    n = g.n
    th = m[0]
    v1 = m[2]
    v2 = m[3]
    s = math.sin(th)
    c = math.cos(th)
    t1 = n.B_theta * v1 + n.tau_g * s + n.K_G * v2 * w1 * c - n.a_theta * v2 * v2 * s * c
    return t1, n.B_psi * v2


@inline
def _alpha(g: Record, m: Vec) -> tuple[float, float]:
    return g.n.a_theta, g.n.I_psi * max(math.sin(m[0]), SIN_FLOOR)


@inline
def init_core(m: Vec, ref: Vec, g: Record) -> Vec:
    """Zero integrals; the actuator observer at the hover of the measured elevation; bumpless estimator."""
    n = g.n
    h = hover_inputs(m[0], n)
    a1 = 0.0
    a2 = 0.0
    if g.bumpless and not g.nominal:
        # hold the starting pose: tau_dis_hat(0) = the torques of hover (gravity; the reaction on the tail)
        al = _alpha(g, m)
        hold1 = rotor_torque(h[0], n.a1, n.b1)
        hold2 = rotor_torque(h[1], n.a2, n.b2)
        if g.estimator == 0:  # -alpha I/(3T^2) with I = L: I = -3 T^2 tau/alpha
            a1 = -3.0 * g.est1 * g.est1 * hold1 / al[0]
            a2 = -3.0 * g.est2 * g.est2 * hold2 / al[1]
        elif g.estimator == 2:  # d_hat = -tau/alpha
            a1 = -hold1 / al[0]
            a2 = -hold2 / al[1]
    return (0.0, 0.0, a1, a2, a1, a2, h[0], h[0], h[1], h[1], h[0], 0.0, 0.0)


@inline
def output_core(t: float, m: Vec, ref: Vec, xc: Vec, g: Record) -> tuple[Vec, Vec]:
    """``u = (u1, u2, 0)`` [MU] and the diagnostics, from the SMRIC terms (46)-(49) per axis."""
    n = g.n
    e1 = m[0] - ref[0]
    e2 = m[1] - ref[1]
    ed1 = m[2] - ref[2]
    ed2 = m[3] - ref[3]
    sig1 = integral_sigma(ed1, e1, xc[0], g.lam1, g.gam1)
    sig2 = integral_sigma(ed2, e2, xc[1], g.lam2, g.gam2)
    al = _alpha(g, m)
    teq1 = tau_eq(al[0], ref[4], e1, ed1, g.lam1, g.gam1)
    teq2 = tau_eq(al[1], ref[5], e2, ed2, g.lam2, g.gam2)
    if g.estimator == 2:  # NDOB: tau_dis_hat = -alpha d_hat, d_hat = z + L v
        dh1 = tau_dis_hat(al[0], xc[2] + g.est1 * m[2], 0.0)
        dh2 = tau_dis_hat(al[1], xc[3] + g.est2 * m[3], 0.0)
    else:
        dh1 = tau_dis_hat(al[0], _eta1_sigma(g, g.est1, xc[2], xc[4], sig1), 0.0)
        dh2 = tau_dis_hat(al[1], _eta1_sigma(g, g.est2, xc[3], xc[5], sig2), 0.0)
    tv1 = tau_v(al[0], g.eta2_1, sig1, g.switching, g.phi1, 0.0)
    tv2 = tau_v(al[1], g.eta2_2, sig2, g.switching, g.phi2, 0.0)
    kn = _known_torques(g, m, xc[7])
    tau1 = teq1 + kn[0] + dh1 + tv1
    wd1 = rotor_inverse(tau1, n.a1, n.b1)
    # unclipped: the loop clips to [-1, 1] (and counts it); the observer sees the applied u
    u1 = _lag_command(wd1, xc[6], xc[7], n.T1, g.tc1, g.lag_compensation)
    tau2 = teq2 + kn[1] + dh2 + tv2
    if g.nominal:
        tau2 += reaction_torque(xc[10], u1, n)  # the tail also carries the main rotor's reaction
    wd2 = rotor_inverse(tau2, n.a2, n.b2)
    ff = _tail_ff(g, ref, xc)
    mb = xc[8] - xc[11]  # the feedback path's share of the motor states (superposition)
    wb = xc[9] - xc[12]
    if g.tail_order == 1 and g.lag_compensation:
        u2 = ff[1] + mb + g.t2d / g.tc2 * (wd2 - ff[0] - mb)
    else:
        u2 = ff[1] + _lag_command(wd2 - ff[0], mb, wb, g.t2d, g.tc2, g.lag_compensation)
    # sigma and the feed-forward command go out with the diagnostics: the update reuses them (once per tick)
    return (u1, u2, 0.0), (sig1, sig2, dh1, dh2, 0.5 * (sig1 * sig1 + sig2 * sig2), wd1, wd2, ff[1])


@inline
def _motor(u: float, m: float, w: float, T: float, dt: float) -> tuple[float, float]:
    """Exact ZOH step of ``w = u/(T s + 1)^2`` (states ``m`` first lag, ``w`` second)."""
    e = math.exp(-dt / T)
    return u + (m - u) * e, u + (w - u) * e + (m - u) * (dt / T) * e


@inline
def update_core(t: float, dt: float, m: Vec, ref: Vec, xc: Vec, u: Vec, diag: Vec, g: Record) -> Vec:
    """The law's difference equations over the measured period ``dt``, driven by the applied ``u``.

    ``diag`` is this tick's output diagnostics: sigma (``diag[0:2]``) and the tail's feed-forward
    command (``diag[7]``) are taken from there, computed once per tick by :func:`output_core`.
    """
    n = g.n
    e1 = m[0] - ref[0]
    e2 = m[1] - ref[1]
    sig1 = diag[0]
    sig2 = diag[1]
    a1, a2, b1, b2 = xc[2], xc[3], xc[4], xc[5]
    # conditional integration: sigma > 0 asks for less thrust; at -1 MU it cannot get it
    h1 = 0.0 if g.anti_windup and ((u[0] <= -1.0 and sig1 > 0) or (u[0] >= 1.0 and sig1 < 0)) else 1.0
    h2 = 0.0 if g.anti_windup and ((u[1] <= -1.0 and sig2 > 0) or (u[1] >= 1.0 and sig2 < 0)) else 1.0
    if g.estimator == 0:  # lead RIC: I += dt sigma, L += (1 - exp(-dt/T)) (I - L)  (with the new I)
        a1 = a1 + h1 * dt * sig1
        a2 = a2 + h2 * dt * sig2
        b1 = b1 + (1.0 - math.exp(-dt / g.est1)) * (a1 - b1)
        b2 = b2 + (1.0 - math.exp(-dt / g.est2)) * (a2 - b2)
    elif g.estimator == 2:  # NDOB: z' = -L z - L (L v + (tau_act - tau_known)/alpha), forward Euler
        al = _alpha(g, m)
        kn = _known_torques(g, m, xc[7])
        tact1 = rotor_torque(xc[7], n.a1, n.b1)
        tact2 = rotor_torque(xc[9], n.a2, n.b2) - (reaction_torque(xc[10], u[0], n) if g.nominal else 0.0)
        a1 = a1 + dt * (-g.est1 * a1 - g.est1 * (g.est1 * m[2] + (tact1 - kn[0]) / al[0]))
        a2 = a2 + dt * (-g.est2 * a2 - g.est2 * (g.est2 * m[3] + (tact2 - kn[1]) / al[1]))
    m1, w1 = _motor(u[0], xc[6], xc[7], n.T1, dt)
    m2, w2 = _motor(u[1], xc[8], xc[9], g.t2d, dt)
    zr = u[0] + (xc[10] - u[0]) * math.exp(-dt / n.Tpr)
    mf, wf = _motor(diag[7], xc[11], xc[12], g.t2d, dt)
    return (xc[0] + h1 * dt * e1, xc[1] + h2 * dt * e2, a1, a2, b1, b2, m1, w1, m2, w2, zr, mf, wf)


_CORE = LawCore(init=init_core, output=output_core, update=update_core)

_GAINS_DOC = {"lam_theta": "Lambda_1 [1/s]", "lam_psi": "Lambda_2 [1/s]", "gam_theta": "Gamma_1 [1/s^2]",
              "gam_psi": "Gamma_2 [1/s^2]", "eta2_theta": "eta2_1 [rad/s^2]", "eta2_psi": "eta2_2 [rad/s^2]",
              "phi_theta": "phi_1 [rad/s]", "phi_psi": "phi_2 [rad/s]", "tc_main": "T_c1 [s]", "tc_tail": "T_c2 [s]"}
#: The estimator's gain names per law: (elevation, azimuth).
_EST = {Estimator.LEAD: ("T_theta", "T_psi"), Estimator.STATIC: ("TQ_theta", "TQ_psi"),
        Estimator.NDOB: ("L_theta", "L_psi")}
_OPTIONS = {"switching": "sat", "nominal": True, "lag_compensation": True, "bumpless": True, "anti_windup": False}
_CHOICES = {"switching": tuple(SWITCHING), "nominal": (True, False), "lag_compensation": (True, False),
            "bumpless": (True, False), "anti_windup": (True, False)}


def _build(name: str, est: Estimator) -> Any:
    def build(gains: dict[str, float], options: dict[str, Any]) -> ControlLaw:
        k1, k2 = _EST[est]
        opts = {**_OPTIONS, **options}
        for key in ("nominal", "lag_compensation", "bumpless", "anti_windup"):
            if not isinstance(opts[key], bool):
                raise ConfigError(f"must be true or false, got {opts[key]!r}", f"controllers.{name}.options.{key}")
        record = Record(lam1=gains["lam_theta"], lam2=gains["lam_psi"], gam1=gains["gam_theta"],
                        gam2=gains["gam_psi"], est1=gains[k1], est2=gains[k2], eta2_1=gains["eta2_theta"],
                        eta2_2=gains["eta2_psi"], phi1=gains["phi_theta"], phi2=gains["phi_psi"],
                        tc1=gains["tc_main"], tc2=gains["tc_tail"], t2d=gains["T2_design"],
                        tail_order=int(gains["tail_order"]), tcf2=gains["tc_tail_ff"], preview=gains["preview"],
                        estimator=int(est),
                        switching=int(SWITCHING[opts["switching"]]), nominal=opts["nominal"],
                        lag_compensation=opts["lag_compensation"], bumpless=opts["bumpless"],
                        anti_windup=opts["anti_windup"], n=NOMINAL)
        for key in (k1, k2, "phi_theta", "phi_psi", "tc_main", "tc_tail", "tc_tail_ff", "T2_design"):
            if gains[key] <= 0:
                raise ConfigError(f"must be > 0, got {gains[key]}", f"controllers.{name}.gains.{key}")
        if not (math.isfinite(gains["preview"]) and gains["preview"] >= 0):
            raise ConfigError(f"must be a number of seconds >= 0, got {gains['preview']}",
                              f"controllers.{name}.gains.preview")
        if gains["tail_order"] not in (1, 2):
            raise ConfigError(f"must be 1 or 2, got {gains['tail_order']}", f"controllers.{name}.gains.tail_order")
        what = {Estimator.LEAD: "lumped disturbance torque (phase-lead RIC (76))",
                Estimator.STATIC: "lumped disturbance torque (first-order Q RIC)",
                Estimator.NDOB: "lumped disturbance torque (NDOB)"}[est]
        return ControlLaw(name=name, gains=dict(gains), options=opts, record=record, states=STATES,
                          diagnostics=DIAGNOSTICS, core=_CORE, needs_ydot=True, estimates=what,
                          preview=gains["preview"])
    return build


#: Lag-aware defaults (docs/ce150-design.md §3: `smric study ce150 tune`, stages 1-2 for smric); the printed design is configs/ce150-printed.toml.
_COMMON = {"lam_theta": 3.0, "lam_psi": 1.5, "gam_theta": 4.5, "gam_psi": 0.25, "eta2_theta": 3.369,
           "eta2_psi": 3.960, "phi_theta": 1.084, "phi_psi": 0.423, "tc_main": 0.070, "tc_tail": 0.058,
           "T2_design": NOMINAL.T2, "tail_order": 2.0, "tc_tail_ff": 0.03, "preview": 0.0}

SMRIC = ControllerSpec(
    name="smric", description="I-SMRIC (75): integral SMC with the phase-lead RIC (76), lag-aware options",
    plants=("ce150",), gains={**_COMMON, "T_theta": 1.135, "T_psi": 0.7692}, options=_OPTIONS, choices=_CHOICES,
    build_law=_build("smric", Estimator.LEAD))
RIC_ISMC = ControllerSpec(
    name="ric-ismc", description="RIC-based I-SMC with a first-order Q filter (eta1 = 1/T_Q)", plants=("ce150",),
    gains={**_COMMON, "TQ_theta": 1.0, "TQ_psi": 1.0}, options=_OPTIONS, choices=_CHOICES,
    build_law=_build("ric-ismc", Estimator.STATIC))
NDOB_ISMC = ControllerSpec(
    name="ndob-ismc", description="NDOB-based I-SMC (observer on each axis's acceleration)", plants=("ce150",),
    gains={**_COMMON, "L_theta": 20.0, "L_psi": 20.0}, options=_OPTIONS, choices=_CHOICES,
    build_law=_build("ndob-ismc", Estimator.NDOB))
