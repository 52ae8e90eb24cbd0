"""The Monte Carlo loops of a generated module: ``block`` (``LANES`` plants side by side) and ``batch`` (blocks over threads).

``block`` runs, in each lane, exactly the sampled loop's operations in its order (the sensor, the
law's step, the RK4 substeps of :mod:`~smric_cli.loopgen.rk4`) with online metrics; only the place
of the numbers in memory differs (structure of arrays, a column per lane), and, with
``vector=True``, the sines and cosines a core declares (:class:`~smric_cli.kernels.TrigSplit`),
which come from libmvec for the whole block (a few ulp from libm, :mod:`~smric_cli.kernels.vecmath`).
"""

from __future__ import annotations

import textwrap

from smric_cli.loopgen import rk4
from smric_cli.loopgen.context import Gen, tup
from smric_cli.loopgen.tick_source import advance_source, law_step_source, tick_source


def inlined_source(g: Gen) -> str:
    """``NAME_B``: every core and per-tick part the hot loops (``block``, ``sampled``) call, inlined by numba.

    At the loops' many call sites LLVM keeps them calls; inlined, the block's lane loops around the RHS
    vectorise, and what the law computes from its gains and dt alone (its ``exp(-dt/T)`` decays) is
    hoisted out of the tick loop.  The other entries (``step``, ``advance``, ``device``) link the parts
    as compiled, cached functions.
    """
    plant, law = g.plant, g.law
    trig = plant.core.trig is not None
    ltrig = law.core.trig is not None
    names = ["RHS", "SENSE_DEV", "SENSE_HOST", "C_INIT", "C_OUT", "C_UPDATE" if law.core.deriv is None else "C_DERIV"]
    names += [n for n, on in (("TRIG_ARGS", trig), ("RHS_GIVEN", trig), ("CONSTRAIN", plant.core.constrain is not None),
                              ("FLAGS", plant.core.flags is not None), ("LAW_TRIG_ARGS", ltrig),
                              ("C_OUT_GIVEN", ltrig)) if on]
    if g.compiled:
        defs = ["_binline = numba.njit(inline='always', error_model='numpy')"]
        defs += [f"{n}_B = _binline({n}.py_func)" for n in names]
    else:
        defs = ["_binline = lambda f: f"] + [f"{n}_B = {n}" for n in names]
    defs.append(f"RHS_LANES = {'RHS_GIVEN' if trig else 'RHS'}_B")

    def inlined(src: str, *callees: str) -> str:
        src = src.replace("@_jit", "@_binline")
        for n in callees:
            src = src.replace(f"{n}(", f"{n}_B(")
        return src

    law_names = ("C_INIT", "C_OUT_GIVEN", "C_OUT", "C_UPDATE", "C_DERIV")
    parts = [inlined(law_step_source(g, "LAW_STEP"), "LAW_STEP", *law_names)]
    if ltrig:
        parts.append(inlined(law_step_source(g, "LAW_STEP_GIVEN", "C_OUT_GIVEN(t, m, ref, xc, g, trig)", ", trig"),
                             "LAW_STEP_GIVEN", *law_names))
    parts.append(inlined(tick_source(), "SENSE_HOST", "LAW_STEP", "TICK"))
    parts.append(inlined(advance_source(g), "RHS", "CONSTRAIN", "ADVANCE"))
    return "\n".join(defs) + "\n\n\n" + "\n\n\n".join(parts)


def block_source(g: Gen) -> str:
    """Source of ``block``: ``LANES`` plants side by side, structure of arrays (a column per lane).

    Each lane runs exactly the sampled loop's operations in its order (the sensor, ``LAW_STEP``, the
    RK4 substeps); only the place of the numbers in memory differs.  With a
    :class:`~smric_cli.kernels.TrigSplit` of the plant, every RK stage gathers the lanes' angles into a
    row and takes their sines/cosines in one vector call; with one of the law, every tick does the
    same for the law's output (``vector=True``: libmvec, a few ulp from libm; ``vector=False``:
    ``math.sin``/``math.cos``, the same bits as ``sampled``).  A lane that stops (non-finite control
    or state) is marked done and its state reset to ``x0``, so that it keeps the shared vector calls
    on their fast paths; it reports nothing more.
    """
    plant, law, s, fin, prow = g.plant, g.law, g.s, g.fin, g.prow
    # Each lane runs its own variant (a law record and sensor parameters: a row of GF and SPV, VI[b] the
    # row of plant b), so that candidates x plants of a tuning generation are the lanes of one batch.
    rebuild = g.rebuild_row(law.record, "GF", "gi")
    sprec = g.rebuild_row(g.sensor.params, "SPV", "gi")
    trig = plant.core.trig if plant.core is not None else None
    na = len(trig.funcs) if trig is not None else 0
    ltrig = law.core.trig if law.core is not None else None
    nla = len(ltrig.funcs) if ltrig is not None else 0
    constrain = plant.core is not None and plant.core.constrain is not None
    # Lane arrays are flat, row i of lane l at i * LANES + l: constant strides let LLVM prove the rows
    # apart and vectorise the lane loops of the plant (the RHS, the RK4 updates) across lanes.
    lane = lambda arr, n: tup(arr + "[{i} * LANES + l]", n)  # noqa: E731
    put = lambda arr, v, n, ind: "\n".join(  # noqa: E731
        f"{ind}{arr}[{i} * LANES + l] = {v}[{i}]" for i in range(n)) or f"{ind}pass"
    npar = len(plant.params)
    # The lane's parameter record from the parameter-major copy PT (or the row itself, for a plant
    # whose cores take the vector).
    pl = ("PL[l]" if plant.param_type is None else
          "PARAMS(" + ", ".join(f"PT[{i} * LANES + l]" for i in range(npar)) + ")")
    yidx = list(plant.output_index)
    D = s.delay

    def stage(t: str, src: str, w: str, out: str) -> str:
        """``out[:, l] = f(t, src[:, l], U[:, l], w, PL[l])`` for every lane."""
        ind = "            "
        if trig is None:
            return (f"{ind}for l in range(LANES):\n"
                    f"{ind}    d = RHS_LANES({t}, {lane(src, s.nx)}, {lane('U', s.nu)}, {w}, {pl})\n"
                    + put(out, "d", s.nx, ind + "    "))
        lines = [f"{ind}for l in range(LANES):",
                 f"{ind}    a = TRIG_ARGS_B({t}, {lane(src, s.nx)}, {pl})"]
        lines += [f"{ind}    A[{i} * LANES + l] = a[{i}]" for i in range(na)]
        lines += [f"{ind}v{fn}(A[{i} * LANES:{i + 1} * LANES], S[{i} * LANES:{i + 1} * LANES], vector)"
                  for i, fn in enumerate(trig.funcs)]
        lines += [f"{ind}for l in range(LANES):",
                  f"{ind}    d = RHS_LANES({t}, {lane(src, s.nx)}, {lane('U', s.nu)}, {w}, {pl}, "
                  f"{lane('S', na)})",
                  put(out, "d", s.nx, ind + "    ")]
        return "\n".join(lines)

    def each(target: str, f: rk4.Formula) -> str:
        """``target[i, l] = f(X[i, l], K*[i, l])`` for every lane and state."""
        return (f"            for i in range({s.nx}):\n"
                f"                for l in range(LANES):\n"
                f"                    {target}[i * LANES + l] = "
                + f("X[i * LANES + l]", lambda n: f"K{n}[i * LANES + l]"))

    def rk_stage(n: int, t: str, row: int, src: str | None) -> str:
        r = f"3 * j + {row}" if row else "3 * j"
        return (src + "\n" if src else "") + stage(t, "X" if src is None else "XS", g.row_w(r), f"K{n}")

    constrain_src = ""
    if constrain:
        constrain_src = (f"\n            for l in range(LANES):\n"
                         f"                x = CONSTRAIN_B({lane('X', s.nx)}, {pl})\n"
                         + put("X", "x", s.nx, "                "))
    # Branch-free per lane (selects, no stores under a branch): a stopped lane (DONE < n_rows) keeps
    # its values, and outside a window a term adds +0.0 (exact: the sums are >= +0).
    metrics = "\n".join(f"""            e = abs(X[{yidx[i]} * LANES + l] - ref[{i}])
            MEFIN[{i}, l] = e if live else MEFIN[{i}, l]
            MIAE[{i}, l] += e * w_int if live else 0.0
            MISE[{i}, l] += e * e * w_int if live else 0.0
            MEMAX[{i}, l] = e if live and peak and e > MEMAX[{i}, l] else MEMAX[{i}, l]
            MERES[{i}, l] = e if live and resid and e > MERES[{i}, l] else MERES[{i}, l]""" for i in range(s.ny))
    if ltrig is None:
        law_args = "            pass"
        law_call = "LAW_STEP_B(k, t, tc, m, ref, xc, g, u_lo, u_hi)"
    else:
        law_args = "\n".join(["            a = LAW_TRIG_ARGS_B(t, m, ref, xc, g)"]
                              + [f"            CA[{i} * LANES + l] = a[{i}]" for i in range(nla)]
                              + [f"        v{fn}(CA[{i} * LANES:{i + 1} * LANES], CV[{i} * LANES:{i + 1} * LANES], vector)"
                                 for i, fn in enumerate(ltrig.funcs)])
        law_call = f"LAW_STEP_GIVEN_B(k, t, tc, m, ref, xc, g, u_lo, u_hi, {lane('CV', nla)})"
    ring = g.ring("            ", lambda r, i: f"RB[{r}, {i}, l]")

    def pass2(g_line: str, note: str) -> str:
        return f"""        for l in range(LANES):  # pass 2: the law{note}
            if DONE[l] < n_rows:
                continue
{g_line}
            m = {lane('M', s.nm)}
            xc = {lane('XC', s.nxc)}
            xc, ucmd, u, diag, xc_next = {law_call}
            if not ({fin("ucmd", s.nu)}):
                DONE[l] = k
                running -= 1
                continue
{put("U", "u", s.nu, "            ")}
            clipped = False
            for i in range({s.nu}):
                MSAT[i, l] += 1.0 if peak and ucmd[i] != u[i] else 0.0
                clipped = clipped or ucmd[i] != u[i]
                MTV[i, l] += abs(u[i] - UP[i, l]) if peak and k > 0 else 0.0
                UP[i, l] = u[i]
            MSAT[{s.nu}, l] += 1.0 if peak and clipped else 0.0
            if not last:
{put("XC", "xc_next", s.nxc, "                ")}"""
    # Two copies of the law's pass: with one design in the whole block (a Monte Carlo batch, a tuning
    # candidate filling its blocks) its record is loop-invariant, so what the law computes from the
    # gains and dt alone (its exp(-dt/T) decays) is hoisted out of the tick loop; else per lane.
    law_pass = ("        if uniform:\n" + textwrap.indent(pass2("            g = g0", " (the block's one design)"), "    ")
                + "\n        else:\n" + textwrap.indent(pass2(f"            gi = GL[l]\n            g = {rebuild}", ""), "    "))
    # A stop is judged on every state the integration reaches (each substep, from t = 0), not on ticks.
    flags = ("\n            for l in range(LANES):\n"
             f"                MFLG[l] += 1.0 if DONE[l] == n_rows and FLAGS_B({lane('X', s.nx)}, {pl}) != 0 else 0.0"
             if plant.core.flags is not None else "")
    rb_alloc = f"\n    RB = np.zeros(({D + 1}, {s.nraw}, LANES))" if D else ""
    pl_alloc = "\n    PL = np.empty((LANES, P.shape[1]))  # row-major too: the cores take the vector" if plant.param_type is None else ""
    pl_copy = "\n        PL[l] = P[src]" if plant.param_type is None else ""
    lanes_rhs = inlined_source(g)
    return f"""{lanes_rhs}


@_bjit
def block(b0, x0, P, GF, SPV, VI, wtab, rtab, ntab, substeps, h, period, needs_dx, u_lo, u_hi, onset, resid_from, vector,
          IAE, ISE, EMAX, ERES, EFIN, ROWS, XF, XCF, SAT, TV, FLG):
    # Plants b0 .. b0 + nb - 1 in lanes 0 .. nb - 1; spare lanes hold a copy of plant b0 and idle at x0
    # as stopped lanes do (no sensor, no law: only the shared vector loops), unreported.
    n_rows = rtab.shape[0]
    nb = min(LANES, P.shape[0] - b0)
    tc = h * substeps
    h2 = 0.5 * h
    h6 = h / 6.0
    # Private copies (no refcount traffic shared across threads), flat: row i of lane l at i * LANES + l.
    PT = np.empty(P.shape[1] * LANES)  # the parameters, parameter-major{pl_alloc}
    X = np.empty({s.nx} * LANES)
    XS = np.empty({s.nx} * LANES)
    K1 = np.empty({s.nx} * LANES)
    K2 = np.empty({s.nx} * LANES)
    K3 = np.empty({s.nx} * LANES)
    K4 = np.empty({s.nx} * LANES)
    U = np.zeros({s.nu} * LANES)
    XC = np.zeros({s.nxc} * LANES)
    SS = np.zeros({s.nss} * LANES)
    M = np.zeros({s.nm} * LANES){rb_alloc}
    A = np.zeros({na} * LANES)  # the plant's angles and their sines/cosines
    S = np.zeros({na} * LANES)
    CA = np.zeros({nla} * LANES)  # the law's
    CV = np.zeros({nla} * LANES)
    DONE = np.full(LANES, n_rows)
    GL = np.empty(LANES, np.int64)  # each lane's variant
    uniform = True  # one variant in the whole block
    for l in range(LANES):
        src = b0 + l if l < nb else b0
        GL[l] = VI[src]
        uniform = uniform and GL[l] == VI[b0]
        for i in range(P.shape[1]):
            PT[i * LANES + l] = P[src, i]{pl_copy}
        for i in range({s.nx}):
            X[i * LANES + l] = x0[i]
    gi = GL[0]
    g0 = {rebuild}
    MIAE = np.zeros(({s.ny}, LANES))  # the metrics, per lane; written out at the end
    MISE = np.zeros(({s.ny}, LANES))
    MEMAX = np.zeros(({s.ny}, LANES))
    MERES = np.zeros(({s.ny}, LANES))
    MEFIN = np.full(({s.ny}, LANES), math.nan)
    MSAT = np.zeros(({s.nu + 1}, LANES))  # ticks with the input clipped, from onset (last row: any input)
    MTV = np.zeros(({s.nu}, LANES))  # total variation of the input, from onset
    UP = np.zeros(({s.nu}, LANES))  # the previous tick's input
    MFLG = np.zeros(LANES)  # substeps ending with the plant's flags set (e.g. on a mechanical stop), from t = 0
    for l in range(nb, LANES):
        DONE[l] = -1  # a spare lane: stopped before the start
    running = nb
    for k in range(n_rows):
        t = k * tc
        t_log = k * period
        j0 = k * substeps
        ref = {g.ref_row("k")}
        w = {g.row_w('3 * j0')}
        nz = {tup("ntab[k, {i}]", s.nraw)}
        last = k == n_rows - 1
        peak = t_log >= onset
        for l in range(LANES):  # pass 1: the sensor, the law's initial state (and the law's angles)
            if DONE[l] < n_rows:
                continue
            p = {pl}
            gi = GL[l]
            g = {rebuild}
            sp = {sprec}
            x = {lane('X', s.nx)}
            dx = RHS_B(t, x, {lane('U', s.nu)}, w, p) if needs_dx else {tup("0.0", s.nx)}
            raw = SENSE_DEV_B(t, x, dx, p, nz, sp)
{ring}
            m, ss = SENSE_HOST_B(k, raw, {lane('SS', s.nss)}, tc, sp)
{put("M", "m", s.nm, "            ")}
{put("SS", "ss", s.nss, "            ")}
            xc = C_INIT_B(m, ref, g) if k == 0 else {lane('XC', s.nxc)}
{put("XC", "xc", s.nxc, "            ")}
{law_args}
{law_pass}
        w_int = period if t_log >= onset and not last else 0.0  # left Riemann sum: the last tick holds for no time
        resid = t_log >= resid_from
        for l in range(LANES):
            live = DONE[l] == n_rows
{metrics}
        if last or running == 0:
            break
        for s in range(substeps):
            j = j0 + s
            ts = j * h
{rk4.step(rk_stage, lambda f: each("XS", f), lambda f: each("X", f))}{constrain_src}{flags}
        for l in range(LANES):
            if DONE[l] == n_rows:
                x = {lane('X', s.nx)}
                if {fin("x", s.nx)}:
                    continue
                DONE[l] = k + 1
                running -= 1
            for i in range({s.nx}):  # a stopped lane idles at x0
                X[i * LANES + l] = x0[i]
    for l in range(nb):
        b = b0 + l
        for i in range({s.ny}):
            IAE[b, i] = MIAE[i, l]
            ISE[b, i] = MISE[i, l]
            EMAX[b, i] = MEMAX[i, l]
            ERES[b, i] = MERES[i, l]
            EFIN[b, i] = MEFIN[i, l]
        ROWS[b] = DONE[l]
        FLG[b] = MFLG[l]
        for i in range({s.nu}):
            SAT[b, i] = MSAT[i, l]
            TV[b, i] = MTV[i, l]
        SAT[b, {s.nu}] = MSAT[{s.nu}, l]
        ok = DONE[l] == n_rows  # a stopped plant has no final state (as the generic batch reports it)
        for i in range({s.nx}):
            XF[b, i] = X[i * LANES + l] if ok else math.nan
        for i in range({s.nxc}):
            XCF[b, i] = XC[i * LANES + l] if ok else math.nan"""




def batch_source(g: Gen) -> str:
    """``block`` and ``batch``: the blocks of a batch over threads (:mod:`~smric_cli.loopgen.threads`; the
    compiled block releases the GIL; Python blocks hold it, so they run in the caller's thread)."""
    return block_source(g) + f"""


def batch(x0, P, GF, SPV, VI, wtab, rtab, ntab, substeps, h, period, needs_dx, u_lo, u_hi, onset, resid_from, vector,
          IAE, ISE, EMAX, ERES, EFIN, ROWS, XF, XCF, SAT, TV, FLG):
    over_blocks((P.shape[0] + LANES - 1) // LANES, lambda blk: block(
        blk * LANES, x0, P, GF, SPV, VI, wtab, rtab, ntab, substeps, h, period, needs_dx, u_lo, u_hi, onset,
        resid_from, vector, IAE, ISE, EMAX, ERES, EFIN, ROWS, XF, XCF, SAT, TV, FLG), {g.compiled})"""
