r"""The trial map u_l -> e of the model's closed loop, with its exact derivatives.

A model-based learning law needs one thing from the simulator: the map from a trial's
learning input to its tracking error, for the controller's own model of the arm,

.. math::

    \mathcal F:\; u_l = (u_l(t_0), \dots, u_l(t_N)) \;\mapsto\;
    e = (e(t_0), \dots, e(t_N)), \qquad e = q_r - q,

and its derivatives around the operating point of trial i: the Jacobian-vector product
:math:`J v`, the vector-Jacobian product :math:`J^T w` (reverse mode: one backward sweep
through the trial, no N x N matrix) and the per-sample linearisation

.. math::

    \delta x_{k+1} = A_k\,\delta x_k + B_k\,\delta u_l(t_k), \qquad
    \delta e(t_k) = C_k\,\delta x_k, \qquad \delta x_0 = 0,

of which J is the lifted form: :math:`J_{jk} = C_j A_{j-1}\cdots A_{k+1} B_k` for j > k and 0
otherwise (e(t_j) does not depend on u_l(t_k) for k >= j: the input is held over the step after
t_k; u_l(t_N) acts on nothing).

The closed loop is the simulator's own: a :class:`rcopt.simulation.ClosedLoopRollout` whose
plant *is* the model (``ClosedLoopRollout(model, model, ...)``, fixed base). Its RK4 step
(``rollout.step``), accumulated over the trial with ``mapaccum`` as the rollout does, is what
is differentiated, so the map a law inverts is the map the simulator runs. What the model does not
know enters as the torque ``d`` held over each step (the rollout's non-repeating torque
channel). A law sets d to the observer's estimate :math:`\hat\tau_d` of trial i
(:func:`~rcopt.learning.operating_disturbance` of :class:`~rcopt.learning.TrialData`, a
measurement the controller has, not the simulator's true lumped disturbance), so that the
model's trial follows the motion the controller saw, and the linearisation is taken around
trial i; with the observer off d = 0, the model's nominal loop.

This module takes the rollout by duck typing (:class:`RolloutLike`) rather than importing
:mod:`rcopt.simulation`, so that the trial loop of the simulator can import the laws.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol

import casadi as ca
import numpy as np

from rcopt._native import compile_and_load
from rcopt._validation import check_choice
from rcopt.errors import BuildError, CompilerNotFoundError, InputError

__all__ = ["RolloutLike", "TrialPoint", "TrialMap", "LTVLinearisation", "TrialTape", "TapeGraph",
           "accumulate", "buffered_call"]

#: Flags for the derivative code (those of the rollout).
CFLAGS = ("-O3", "-fPIC", "-shared", "-std=c99")
#: Flags of the JVP and VJP sweeps (a gradient law's update runs one or two per trial): GCC
#: may reassociate sums and use reciprocals (not -ffast-math: no flush-to-zero and no
#: finite-math assumption), about 10 % faster; the products change in the round-off only
#: (3e-15 of their largest entry on painting). -fno-semantic-interposition lets GCC inline
#: the generated code's own helpers (casadi_copy, casadi_sq), which -fPIC otherwise calls
#: through the PLT, several times per step (no change to any value).
SWEEP_CFLAGS = (*CFLAGS, "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math",
                "-freciprocal-math", "-fno-math-errno", "-fno-semantic-interposition")


#: mapaccum's nesting for the tape sweeps: a tower of unrolled loops of at most this many
#: iterations (CasADi's default 10). Each level copies its outputs into the next, so the tape
#: (tens of values per step) is copied once per level: 80 gives two levels at N = 6 000 instead
#: of four, 12 % faster forward sweep with the tape on painting.
TAPE_UNROLL = {"base": 80}

#: Operations a derivative sweep recomputes rather than reads from the tape (a few cycles
#: each, against the store and the load of a tape entry); the others (sin, cos, division,
#: square root, ...) are computed once, in the forward sweep.
_CHEAP_OPS = frozenset((ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_NEG, ca.OP_SQ, ca.OP_TWICE,
                        ca.OP_ASSIGN))


def accumulate(
    name: str, fun: ca.Function, n_steps: int, *, reverse: bool = False,
    fixed: tuple[int, ...] = (), base: int = TAPE_UNROLL["base"], last_only: bool = False,
) -> ca.Function:
    r"""``fun`` run over ``n_steps`` steps with its first input carried from step to step, as
    ``fun.mapaccum(name, n_steps, [0], [0])``, forwards or (``reverse``) backwards in time.

    Input 0 of ``fun`` is the accumulator a, output 0 its next value; the inputs in ``fixed``
    are the same at every step (passed once, not stacked); every other input and output is
    stacked, one column per step, in time order. Forwards, step k maps a_k to a_{k+1};
    backwards (an adjoint sweep), step k maps a_{k+1} to a_k, from k = N - 1 down to 0, and
    reads its inputs from column k: the data stay in time order, so no input is reversed
    (reversing a trial's columns costs about as much as a sweep, in numpy or as an index
    table in the generated code). Output 0 holds, in column k, the accumulator that step k
    returned; with ``last_only``, only the one the last step returned (a_N forwards, a_0
    backwards), one column: a sweep that needs no other accumulator neither stores nor
    copies them (the adjoints and tangents of a trial: 6-12 values per step, copied once
    per level).

    The steps are grouped as mapaccum groups them (its ``base`` option): a tower of named
    functions of at most ``base`` calls each (``{name}_{size}``); each level copies its inputs
    and outputs once, so fewer levels copy less (:data:`TAPE_UNROLL`).

    Examples
    --------
    >>> import casadi as ca
    >>> a, x = ca.MX.sym("a"), ca.MX.sym("x")
    >>> f = ca.Function("f", [a, x], [2 * a + x, a])
    >>> F = accumulate("F", f, 3, reverse=True)
    >>> [float(v) for v in F(1.0, ca.DM([[1, 2, 3]]))[0].nz]  # a_3 = 1, a_k = 2 a_{k+1} + x_k
    [25.0, 12.0, 5.0]
    """
    n_in, n_out = fun.n_in(), fun.n_out()
    if n_steps < 1:
        raise InputError(f"{name}: n_steps = {n_steps}; expected at least one step.")
    if 0 in fixed:
        raise InputError(f"{name}: input 0 is the accumulator; expected it not in fixed.")
    levels: dict[int, ca.Function] = {}

    def level(size: int) -> ca.Function:
        if size in levels:
            return levels[size]
        if size <= base:
            sizes, parts = [1] * size, [fun] * size
        else:
            sub = base
            while sub * base < size:
                sub *= base
            q, rem = divmod(size, sub)
            sizes = [sub] * q + ([rem] if rem else [])
            parts = [level(s) for s in sizes]
        acc = ca.MX.sym(fun.name_in(0), fun.sparsity_in(0))
        fixed_in = {i: ca.MX.sym(fun.name_in(i), fun.sparsity_in(i)) for i in fixed}
        stacked = {i: [ca.MX.sym(f"{fun.name_in(i)}_{j}", fun.size1_in(i), s)
                       for j, s in enumerate(sizes)]
                   for i in range(1, n_in) if i not in fixed}
        outs: list[list[Any]] = [[None] * len(sizes) for _ in range(n_out)]
        a = acc
        for j in (reversed(range(len(sizes))) if reverse else range(len(sizes))):
            res = parts[j].call([a, *(fixed_in[i] if i in fixed else stacked[i][j]
                                      for i in range(1, n_in))])
            for o in range(n_out):
                outs[o][j] = res[o]
            a = res[0] if sizes[j] == 1 or last_only else (
                res[0][:, 0 if reverse else sizes[j] - 1])
        ins = [acc, *(fixed_in[i] if i in fixed else ca.horzcat(*stacked[i])
                      for i in range(1, n_in))]
        levels[size] = ca.Function(
            f"{name}_{size}" if size != n_steps else name, ins,
            [a if o == 0 and last_only else ca.horzcat(*outs[o]) for o in range(n_out)],
            [fun.name_in(i) for i in range(n_in)], [fun.name_out(o) for o in range(n_out)])
        return levels[size]

    return level(int(n_steps))


def buffered_call(buffers: threading.local, fun: ca.Function, args: list[np.ndarray]
                  ) -> list[np.ndarray]:
    """Call ``fun`` through CasADi's buffer interface (no DM conversion): ``args`` as
    C-contiguous float arrays, each output a new numpy array, the transpose of its casadi
    shape. The buffer (with the function's work vector) is made once per function in
    ``buffers`` (one per thread) and reused."""
    cache = buffers.__dict__
    entry = cache.get(id(fun))
    if entry is None or entry[0] is not fun:
        entry = cache[id(fun)] = (fun, *fun.buffer())
    _, buf, trigger = entry
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a))
    outs = [np.empty((fun.size2_out(i), fun.size1_out(i))) for i in range(fun.n_out())]
    for i, o in enumerate(outs):
        buf.set_res(i, memoryview(o))
    trigger()
    return outs


def _split_at_tape(
    fun: ca.Function, seeds: set[int], derivative_outputs: set[int]
) -> tuple[list[ca.SX], list[ca.SX], list[ca.SX], list[ca.SX], list[ca.SX]]:
    """Split an SX function with primal and derivative outputs at its tape.

    ``fun``'s algorithm is replayed instruction by instruction. A node is *active* when it
    depends on an input in ``seeds`` (the seeds of the derivatives: adjoints, tangents),
    *primal* when it depends on none. The tape is the set of primal operations other than
    :data:`_CHEAP_OPS` that the derivative outputs need (e.g. cos(q) for the tangent of
    sin(q)), found backwards from them through the cheap primal operations, which the
    derivative functions recompute. Stored by a forward sweep, the tape lets the derivative
    sweeps run without the primal step's expensive operations. The operations and their
    order are ``fun``'s, so the values are its values.

    Returns
    -------
    inputs : list of casadi.SX
        Fresh symbols, one per input of ``fun``.
    tape : list of casadi.SX
        The tape's primal expressions in ``inputs`` (scalars).
    tape_symbols : list of casadi.SX
        One scalar symbol per tape entry.
    primal_outputs : list of casadi.SX
        Each output of ``fun`` in ``inputs`` (the replayed function).
    derivative_outputs : list of casadi.SX
        Each output of ``fun`` in ``inputs`` and ``tape_symbols``, with no operation outside
        :data:`_CHEAP_OPS` but the derivatives' own.
    """
    inputs = [ca.SX.sym(fun.name_in(i), fun.sparsity_in(i)) for i in range(fun.n_in())]
    n_instr = fun.n_instructions()
    ops = [fun.instruction_id(k) for k in range(n_instr)]
    ins = [fun.instruction_input(k) for k in range(n_instr)]
    outs = [fun.instruction_output(k) for k in range(n_instr)]
    leaf = (ca.OP_INPUT, ca.OP_CONST)
    for k, op in enumerate(ops):
        if op == ca.OP_CALL or (op not in (*leaf, ca.OP_OUTPUT) and len(ins[k]) not in (1, 2)):
            raise NotImplementedError(f"{fun.name()}: instruction {k} (operation {op}) is not "
                                      "a unary or binary scalar operation.")
    # pass 1: the instruction each operand comes from, and active or not
    slot: dict[int, int] = {}
    active = [False] * n_instr
    srcs: list[list[int]] = [[] for _ in range(n_instr)]
    roots = []
    for k, op in enumerate(ops):
        if op == ca.OP_OUTPUT:
            if outs[k][0] in derivative_outputs:
                roots.append(slot[ins[k][0]])
            continue
        if op == ca.OP_INPUT:
            active[k] = ins[k][0] in seeds
        elif op != ca.OP_CONST:
            srcs[k] = [slot[i] for i in ins[k]]
            active[k] = any(active[i] for i in srcs[k])
        slot[outs[k][0]] = k
    # backwards from the derivative outputs: expensive primal nodes go on the tape
    seen = set()
    on_tape = set()
    stack = list(roots)
    while stack:
        k = stack.pop()
        if k in seen:
            continue
        seen.add(k)
        if ops[k] in leaf:
            continue
        if not active[k] and ops[k] not in _CHEAP_OPS:
            on_tape.add(k)
            continue
        stack.extend(srcs[k])
    order = sorted(on_tape)
    tape_index = {k: j for j, k in enumerate(order)}
    tape_symbols = [ca.SX.sym(f"tape_{j}") for j in range(len(order))]
    # pass 2: every node's primal value, and its value with the tape entries read
    primal: dict[int, Any] = {}
    deriv: dict[int, Any] = {}
    res_p = [[ca.SX(0)] * fun.nnz_out(i) for i in range(fun.n_out())]
    res_d = [[ca.SX(0)] * fun.nnz_out(i) for i in range(fun.n_out())]
    tape: list[Any] = [None] * len(order)
    for k, op in enumerate(ops):
        if op == ca.OP_OUTPUT:
            res_p[outs[k][0]][outs[k][1]] = primal[ins[k][0]]
            res_d[outs[k][0]][outs[k][1]] = deriv[ins[k][0]]
            continue
        if op == ca.OP_INPUT:
            vp = vd = inputs[ins[k][0]].nz[ins[k][1]]
        elif op == ca.OP_CONST:
            vp = vd = ca.SX(fun.instruction_constant(k))
        else:
            a = [primal[i] for i in ins[k]]
            vp = ca.SX.unary(op, a[0]) if len(a) == 1 else ca.SX.binary(op, a[0], a[1])
            if k in tape_index:
                vd = tape_symbols[tape_index[k]]
                tape[tape_index[k]] = vp
            else:
                b = [deriv[i] for i in ins[k]]
                vd = ca.SX.unary(op, b[0]) if len(b) == 1 else ca.SX.binary(op, b[0], b[1])
        primal[outs[k][0]] = vp
        deriv[outs[k][0]] = vd

    def shaped(res: list[list[Any]]) -> list[ca.SX]:
        out = []
        for i, nz in enumerate(res):
            m = ca.SX(fun.sparsity_out(i))
            for j, v in enumerate(nz):
                m.nz[j] = v
            out.append(m)
        return out

    return inputs, tape, tape_symbols, shaped(res_p), shaped(res_d)


def _trig_of_sums(fun: ca.Function) -> ca.Function:
    r"""``fun`` (SX, scalar operations) with :math:`\sin(a + b)` and :math:`\cos(a + b)`
    computed from the sines and cosines of a and b when the function takes those anyway,

    .. math::

        \sin(a + b) = \sin a\cos b + \cos a\sin b, \qquad
        \cos(a + b) = \cos a\cos b - \sin a\sin b :

    a planar arm's gravity needs :math:`\cos(q_1 + q_2)` beside :math:`\cos q_1` and
    :math:`\cos q_2`, so an RK4 step of the two-link arm takes 8 sine-cosine pairs instead
    of 12 (sincos is the largest part of the forward sweep with the tape) and its tape has
    40 values instead of 48. The values change in the round-off only. Other operations are
    replayed as they are.
    """
    n_instr = fun.n_instructions()
    ops = [fun.instruction_id(k) for k in range(n_instr)]
    ins = [fun.instruction_input(k) for k in range(n_instr)]
    outs = [fun.instruction_output(k) for k in range(n_instr)]
    slot: dict[int, int] = {}
    srcs: dict[int, list[int]] = {}
    for k, op in enumerate(ops):
        if op == ca.OP_CALL:
            raise NotImplementedError(f"{fun.name()}: instruction {k} is a call.")
        if op == ca.OP_OUTPUT:
            continue
        if op not in (ca.OP_INPUT, ca.OP_CONST):
            srcs[k] = [slot[i] for i in ins[k]]
        slot[outs[k][0]] = k
    angles = {srcs[k][0] for k, op in enumerate(ops) if op in (ca.OP_SIN, ca.OP_COS)}
    sums = {a for a in angles if ops[a] == ca.OP_ADD and all(b in angles for b in srcs[a])}
    inputs = [ca.SX.sym(fun.name_in(i), fun.sparsity_in(i)) for i in range(fun.n_in())]
    value: dict[int, Any] = {}  # per instruction
    work: dict[int, Any] = {}  # per work slot, as the algorithm overwrites it
    res = [[ca.SX(0)] * fun.nnz_out(i) for i in range(fun.n_out())]
    for k, op in enumerate(ops):
        if op == ca.OP_OUTPUT:
            res[outs[k][0]][outs[k][1]] = work[ins[k][0]]
            continue
        if op == ca.OP_INPUT:
            v = inputs[ins[k][0]].nz[ins[k][1]]
        elif op == ca.OP_CONST:
            v = ca.SX(fun.instruction_constant(k))
        elif op in (ca.OP_SIN, ca.OP_COS) and srcs[k][0] in sums:
            a, b = (value[j] for j in srcs[srcs[k][0]])
            if op == ca.OP_SIN:
                v = ca.sin(a) * ca.cos(b) + ca.cos(a) * ca.sin(b)
            else:
                v = ca.cos(a) * ca.cos(b) - ca.sin(a) * ca.sin(b)
        else:
            x = [work[i] for i in ins[k]]
            v = ca.SX.unary(op, x[0]) if len(x) == 1 else ca.SX.binary(op, x[0], x[1])
        value[k] = work[outs[k][0]] = v
    shaped = []
    for i, nz in enumerate(res):
        m = ca.SX(fun.sparsity_out(i))
        for j, v in enumerate(nz):
            m.nz[j] = v
        shaped.append(m)
    return ca.Function(fun.name(), inputs, shaped,
                       [fun.name_in(i) for i in range(fun.n_in())],
                       [fun.name_out(i) for i in range(fun.n_out())], {"cse": True})


class RolloutLike(Protocol):
    """What :class:`TrialMap` uses of a :class:`rcopt.simulation.ClosedLoopRollout`."""

    n_steps: int
    sample_time_s: float
    layout: Any  # n, nx, held (= 2 n), stage, n_params (rcopt.trial.RolloutLayout)
    step: ca.Function  # rk4_step(x, acc, held, stages, params) -> (x_next, acc_next, signals)


@dataclass(frozen=True, kw_only=True)
class TrialPoint:
    """The operating point of one trial of the model's loop (everything but u_l)."""

    x0: np.ndarray
    """Initial state (q, dq, z), shape (nx,)."""
    d: np.ndarray
    """Torque held over each step on top of the controller's, shape (N + 1, n_joints), N m
    (the observer's estimate tau_hat of the trial linearised around; zeros for the nominal
    loop)."""
    stages: np.ndarray
    """Stage table of the rollout, shape (N, 3 m) (:class:`rcopt.trial.RolloutLayout`)."""
    params: np.ndarray
    """Kp, Kd and the observer gain, shape (3 n_joints,)."""


@dataclass(frozen=True, kw_only=True)
class LTVLinearisation:
    """Per-sample linearisation of the model's trial (see the module docstring).

    ``A[k]`` and ``B[k]`` for the steps k = 0..N-1, ``C[k]`` for the samples k = 0..N.
    """

    e: np.ndarray
    """Error of the model's trial at the operating point, shape (N + 1, n_joints), rad."""
    A: np.ndarray
    """State transition d x_{k+1} / d x_k, shape (N, nx, nx)."""
    B: np.ndarray
    """Input map d x_{k+1} / d u_l(t_k), shape (N, nx, n_joints), per N m."""
    C: np.ndarray
    """Output map d e(t_k) / d x_k, shape (N + 1, n_joints, nx)."""


@dataclass(frozen=True, kw_only=True)
class TrialTape:
    """What one forward sweep of the model's trial keeps for the derivative sweeps at the same
    point (:meth:`TrialMap.vjp_and_tape`, :meth:`TrialMap.jvp_from_tape`)."""

    states: np.ndarray
    """The model's states (q, dq, z) at the samples, shape (N + 1, nx)."""
    values: np.ndarray
    """Per step k, the primal values of the RK4 step that its tangent and adjoint read,
    shape (N, n_tape)."""


class TapeGraph:
    """A trial of the model's loop with its tape, as CasADi expressions
    (:meth:`TrialMap.tape_graph`): the states and the tape, and the products :math:`J^T w`
    and :math:`J v` at that point by the sweeps that read the tape.

    Attributes
    ----------
    x : casadi.MX, shape (nx, N + 1)
        The states at the samples.
    tape : casadi.MX, shape (n_tape, N)
        Per step, the primal values its tangent and adjoint read.
    """

    def __init__(self, trial_map: TrialMap, x: ca.MX, tape: ca.MX, held: ca.MX,
                 stages: ca.MX, params: ca.MX) -> None:
        self._tm = trial_map
        self.x, self.tape = x, tape
        self._held, self._stages, self._params = held, stages, params
        N, m3 = trial_map.n_steps, trial_map._stage_width
        # the steps' columns, sliced once for both sweeps (each slice is a copy of the trial's
        # states and inputs in the generated code)
        self._steps = (x[:, :N], held[:, :N])
        end = stages[2 * m3 // 3 :, N - 1]
        self._stage_end = ca.vertcat(end, end, end)  # the last sample's, as in the rollout

    def vjp(self, w: ca.MX, *, then: tuple[ca.Function, Any, list[ca.MX]] | None = None
            ) -> Any:
        r""":math:`J^T w`, shape (n, N + 1), for w of shape (n, N + 1): the adjoint swept back
        from :math:`\lambda_N = C_N^T w_N`, :math:`(J^T w)_k = B_k^T\lambda_{k+1}`, and 0 at
        t_N (u_l(t_N) acts on nothing).

        ``then = (f, a_N, inputs)``: a second backward recursion run in the same sweep,
        step k after the adjoint's, ``f(a_{k+1}, *inputs_k, (J^T w)_k) -> (a_k, y_k)`` (an
        SX function; ``inputs`` of one column per step); returns ``(J^T w, Y)``, Y of shape
        (rows of y, N): one pass over the trial instead of two.
        """
        tm = self._tm
        N, nx, n = tm.n_steps, tm.nx, tm.n_joints
        vjp_step = tm._tape_parts[4]
        lam_N, _ = vjp_step(self.x[:, N], self._held[:, N], self._stage_end, self._params,
                            ca.DM.zeros(nx), w[:, N])
        args = [self.tape, *self._steps, self._stages, self._params,
                w[:, :N]]
        if then is None:
            _, G = tm._tape_sweep_funs[1](lam_N, *args)
            return ca.horzcat(G, ca.DM.zeros(n, 1))
        f, a_N, inputs = then
        sweep = tm._chained_sweep("vjp", f)
        _, G, Y = sweep(ca.vertcat(lam_N, a_N), *args, *inputs)
        return ca.horzcat(G, ca.DM.zeros(n, 1)), Y

    def jvp(self, du: ca.MX | None, *, before: tuple[ca.Function, Any, list[ca.MX]] | None
            = None) -> Any:
        r""":math:`J\,\delta u`, shape (n, N + 1), for du of shape (n, N + 1): the tangent
        swept forward from :math:`\delta x_0 = 0`.

        ``before = (f, a_0, inputs)`` (du None): the direction made in the same sweep by a
        forward recursion ``f(a_k, *inputs_k) -> (a_{k+1}, du_k)`` (an SX function), step k
        before the tangent's; returns ``(J du, DU)``, DU of shape (n, N) (du at t_N acts on
        nothing).
        """
        tm = self._tm
        N, nx, n = tm.n_steps, tm.nx, tm.n_joints
        jvp_step = tm._tape_parts[3]
        args = [self.tape, *self._steps, self._stages, self._params]
        if before is None:
            dx_N, dE = tm._tape_sweep_funs[2](ca.DM.zeros(nx), *args, du[:, :N])
            DU = None
        else:
            f, a_0, inputs = before
            sweep = tm._chained_sweep("jvp", f)
            acc, dE, DU = sweep(ca.vertcat(a_0, ca.DM.zeros(nx)), *args, *inputs)
            dx_N = acc[f.size1_in(0):]  # the sweeps keep the last accumulator only
        _, dE_N = jvp_step(dx_N, self.x[:, N], self._held[:, N], self._stage_end,
                           self._params, ca.DM.zeros(n))
        Jdu = ca.horzcat(dE, dE_N)
        return Jdu if before is None else (Jdu, DU)


class TrialMap:
    """The model's trial map u_l -> e with forward, JVP, VJP and linearisation.

    Parameters
    ----------
    rollout : RolloutLike
        A :class:`rcopt.simulation.ClosedLoopRollout` of the model in closed loop with itself
        (plant = model, fixed base), built with the trial's N and h.
    backend : {"auto", "compiled", "vm"}
        ``"compiled"``: the four functions are generated as C and compiled
        (:func:`rcopt._native.compile_and_load`, cached); ``"vm"``: CasADi's virtual machine;
        ``"auto"``: compiled if a compiler works, else the VM.

    Attributes
    ----------
    forward_function, jvp_function, vjp_function, linearisation_function : casadi.Function
        ``trial_error(x0, u_l, d, stages, params) -> (e, x)``,
        ``trial_jvp(x0, u_l, d, stages, params, du) -> (e, Jdu)``,
        ``trial_vjp(x0, u_l, d, stages, params, w) -> (e, JTw, x)`` (x the states, shape
        (N + 1, nx)),
        ``trial_linearisation(x0, u_l, d, stages, params) -> (e, A, B, C)``; u_l, d, du, w, e
        and Jdu, JTw have shape (N + 1, n); A is (nx, N nx), B (nx, N n), C (n, (N + 1) nx),
        the per-sample blocks side by side.
    jvp_states_function : casadi.Function
        ``trial_jvp_states(x, u_l, d, stages, params, du) -> Jdu``: the JVP given the states
        x of the trial (from ``trial_vjp`` at the same point), without the forward sweep.
    tape_function, vjp_tape_function, jvp_tape_function : casadi.Function
        After :meth:`enable_tape`: ``trial_tape(x0, u_l, d, stages, params) -> (x, tape)``
        (x of shape (nx, N + 1), tape (n_tape, N)), ``trial_vjp_tape(tape, x, u_l, d,
        stages, params, w) -> JTw`` (the reverse sweep, steps N - 1 .. 0, reading its inputs
        in time order) and ``trial_jvp_tape(tape, x, u_l, d, stages, params, du) -> Jdu``:
        the products of :meth:`vjp_and_tape` and :meth:`jvp_from_tape`.
    n_tape : int
        Values per step on the tape (0 before :meth:`enable_tape`).
    backend : str
        What is used: ``"compiled"`` or ``"vm"``.
    build_s : float
        Time to build (and on a cache miss compile), s.
    tape_build_s : float
        Time :meth:`enable_tape` took, s.

    Examples
    --------
    >>> import numpy as np
    >>> from rcopt.dynamics import planar_arm
    >>> from rcopt.simulation import ClosedLoopRollout
    >>> arm = planar_arm([5.0, 3.0], [1.0, 1.0])
    >>> r = ClosedLoopRollout(arm, arm, observer_form="A", n_steps=20, sample_time_s=1e-3,
    ...                       backend="vm")
    >>> tm = TrialMap(r, backend="vm")
    >>> pt = TrialPoint(x0=np.zeros(6), d=np.zeros((21, 2)), stages=np.zeros((20, 24)),
    ...                 params=np.array([100.0, 100, 20, 20, 40, 40]))
    >>> u, v, w = np.ones((21, 2)), np.ones((21, 2)), np.ones((21, 2))
    >>> bool(np.isclose(np.vdot(tm.jvp(pt, u, v), w), np.vdot(v, tm.vjp(pt, u, w))))
    True
    """

    def __init__(self, rollout: RolloutLike, *, backend: str = "auto") -> None:
        t0 = time.perf_counter()
        check_choice("backend", backend, ("auto", "compiled", "vm"))
        self._buffers = threading.local()  # per thread: each function's call buffer
        lay = rollout.layout
        self.n_joints = n = int(lay.n)
        self.nx = nx = int(lay.nx)
        self.n_steps = N = int(rollout.n_steps)
        self.sample_time_s = float(rollout.sample_time_s)
        self._stage_width = 3 * int(lay.stage)
        self._n_params = int(lay.n_params)
        if int(lay.held) != 2 * n:
            raise InputError(
                f"rollout has {lay.held} held inputs per sample; expected 2 n = {2 * n} "
                "(u_l, then the non-repeating torque)."
            )

        x0 = ca.MX.sym("x0", nx)
        u = ca.MX.sym("u_l", N + 1, n)
        d = ca.MX.sym("d", N + 1, n)
        stages = ca.MX.sym("stages", self._stage_width, N)
        params = ca.MX.sym("params", self._n_params)
        args = [x0, u, d, stages, params]
        names = ["x0", "u_l", "d", "stages", "params"]
        held_cols = ca.horzcat(u, d).T  # (2 n, N + 1)
        m3 = self._stage_width
        end = stages[2 * m3 // 3 :, N - 1]
        stage_end = ca.vertcat(end, end, end)  # the last sample's signals, as in the rollout
        # The trial: the simulator's RK4 step accumulated over the N steps (its signals at t_k
        # come from x_k), and the signals of the last sample at t_N.
        # The rollout's step reduced to what the map needs (x_{k+1} and e(t_k)): the same
        # expressions, without the metrics and the other signals, so fewer operations per step.
        jvp_step, vjp_step, step = self._build_step_derivatives(rollout)
        steps = step.mapaccum("model_trial_steps", N, [0], [0])
        X_next, E = steps(x0, held_cols[:, :N], stages, params)
        X = ca.horzcat(x0, X_next)  # (nx, N + 1)
        _, e_last = step(X[:, N], held_cols[:, N], stage_end, params)
        e = ca.horzcat(E, e_last).T  # (N + 1, n): e = q_r - q at the samples

        du = ca.MX.sym("du", N + 1, n)
        w = ca.MX.sym("w", N + 1, n)
        self.forward_function = ca.Function(
            "trial_error", args, [e, X.T], names, ["e", "x"]
        )
        # J du: the tangent dx_k swept forward with the trial, de_k = C_k dx_k
        fwd = jvp_step.mapaccum("trial_jvp_sweep", N, [0], [0])

        def tangent(X: ca.MX) -> ca.MX:
            dX, dE = fwd(ca.DM.zeros(nx), X[:, :N], held_cols[:, :N], stages, params,
                         du[:N, :].T)
            _, dE_N = jvp_step(dX[:, N - 1], X[:, N], held_cols[:, N], stage_end, params,
                               ca.DM.zeros(n))
            return ca.horzcat(dE, dE_N).T

        Jdu = tangent(X)
        # the same sweep at given states (those a VJP at the same point returned): no forward
        x_in = ca.MX.sym("x", N + 1, nx)
        self.jvp_states_function = ca.Function(
            "trial_jvp_states", [x_in, u, d, stages, params, du], [tangent(x_in.T)],
            ["x", "u_l", "d", "stages", "params", "du"], ["Jdu"],
        )
        # J^T w: the adjoint lambda_k swept backward, lambda_N = C_N^T w_N,
        # lambda_k = A_k^T lambda_{k+1} + C_k^T w_k, (J^T w)_k = B_k^T lambda_{k+1}
        lam_N, _ = vjp_step(X[:, N], held_cols[:, N], stage_end, params,
                            ca.DM.zeros(nx), w[N, :].T)
        bwd = vjp_step.mapaccum("trial_vjp_sweep", N, [4], [0])
        rev = slice(N - 1, None, -1) if N > 1 else slice(0, 1)
        _, G = bwd(X[:, rev], held_cols[:, rev], stages[:, rev], params, lam_N, w[rev, :].T)
        JTw = ca.horzcat(G[:, ::-1], ca.DM.zeros(n)).T  # u_l(t_N) acts on nothing
        self.jvp_function = ca.Function(
            "trial_jvp", [*args, du], [e, Jdu], [*names, "du"], ["e", "Jdu"]
        )
        self.vjp_function = ca.Function(
            "trial_vjp", [*args, w], [e, JTw, X.T], [*names, "w"], ["e", "JTw", "x"]
        )
        self.linearisation_function = self._build_linearisation(rollout, args, names, X, e)
        self._tape_parts = (rollout, backend, step, jvp_step, vjp_step)
        self._tape_possible = True
        self.n_tape = 0
        self._tape_sweep_funs: tuple[ca.Function, ca.Function, ca.Function] | None = None
        self._tape_steps: tuple[ca.Function, ca.Function, ca.Function] | None = None
        self._chained: dict[tuple[str, str], ca.Function] = {}
        self._tape_funs: tuple[ca.Function, ca.Function, ca.Function] | None = None
        self.tape_build_s = 0.0

        funs = [self.forward_function, self.jvp_function, self.vjp_function,
                self.linearisation_function, self.jvp_states_function]
        self.backend = "vm"
        if backend != "vm":
            try:
                funs = [compile_and_load(f, CFLAGS if f.name() in ("trial_error",
                                                                  "trial_linearisation")
                                         else SWEEP_CFLAGS, purpose="compile the trial map",
                                         alternative="use backend='vm'")[0] for f in funs]
                self.backend = "compiled"
            except (CompilerNotFoundError, BuildError):
                if backend == "compiled":
                    raise
        self._forward, self._jvp, self._vjp, self._lin, self._jvp_states = funs
        self.build_s = time.perf_counter() - t0

    def _build_step_derivatives(
        self, rollout: RolloutLike
    ) -> tuple[ca.Function, ca.Function, ca.Function]:
        """The RK4 step's tangent and adjoint maps and the step itself (x_{k+1}, e(t_k)) as
        SX functions (expanded, CSE)."""
        n, nx, m3 = self.n_joints, self.nx, self._stage_width
        xs = ca.SX.sym("x", nx)
        acc = ca.SX.sym("acc", rollout.step.size1_in(1))
        held = ca.SX.sym("held", 2 * n)
        st = ca.SX.sym("stages", m3)
        par = ca.SX.sym("params", self._n_params)
        x_next, _, sig = rollout.step(xs, acc, held, st, par)
        e = sig[:n]
        dx = ca.SX.sym("dx", nx)
        du = ca.SX.sym("du", n)
        lam = ca.SX.sym("lam_next", nx)
        w = ca.SX.sym("w", n)
        u = held[:n]
        # one forward sweep in the direction (dx, du) for both outputs
        tangent = ca.jtimes(ca.vertcat(x_next, e), ca.vertcat(xs, u), ca.vertcat(dx, du))
        dx_next, de = tangent[:nx], tangent[nx:]
        # one reverse sweep of the step: x_next^T lam + e^T w, differentiated in x and u
        # (e(t_k) depends on x_k only, so d lag/du = d (x_next^T lam)/du)
        lag = ca.dot(x_next, lam) + ca.dot(e, w)
        grad = ca.gradient(lag, ca.vertcat(xs, u))
        g_x, g_u = grad[:nx], grad[nx:]
        jvp = ca.Function(
            "step_jvp", [dx, xs, held, st, par, du], [ca.densify(dx_next), ca.densify(de)],
            ["dx", "x", "held", "stages", "params", "du"], ["dx_next", "de"], {"cse": True},
        )
        vjp = ca.Function(
            "step_vjp", [xs, held, st, par, lam, w], [ca.densify(g_x), ca.densify(g_u)],
            ["x", "held", "stages", "params", "lam_next", "w"], ["lam", "g"], {"cse": True},
        )
        step = ca.Function(
            "model_step", [xs, held, st, par], [ca.densify(x_next), ca.densify(e)],
            ["x", "held", "stages", "params"], ["x_next", "e"], {"cse": True},
        )
        return jvp, vjp, step

    def enable_tape(self) -> bool:
        """Build (once) :attr:`tape_function`, :attr:`vjp_tape_function` and
        :attr:`jvp_tape_function`, the sweeps of :meth:`vjp_and_tape` and
        :meth:`jvp_from_tape` (compiled as the other functions at their first call), and the
        steps :meth:`tape_graph` puts into a law's own graph. A law that takes a VJP and then
        a JVP at one point calls this when it is made, so that the build is not in its first
        update.

        ``trial_tape`` is the forward sweep that also stores, per step, the expensive primal
        values (sines, cosines, divisions, ...) the step's adjoint and tangent need
        (:func:`_split_at_tape`: 48 on painting, among them partial derivatives such as
        sin(q) for the tangent of cos(q)); ``trial_vjp_tape`` and ``trial_jvp_tape`` then run
        the derivative operations and the step's cheap primal ones (additions and
        multiplications), where ``trial_vjp`` and ``trial_jvp_states`` compute the whole
        primal step again in each (its expensive operations are most of a sweep's time).
        A tape of every primal value the derivatives read (102 on painting) costs more to
        store than it saves. The reverse sweep reads the tape and the other inputs in time
        order, from the last step to the first (:func:`accumulate` with ``reverse=True``):
        nothing is reversed. The operations are the same ones, so the products agree with
        :meth:`vjp` and :meth:`jvp` to round-off.

        Returns
        -------
        bool
            Whether the tape sweeps exist: False (and nothing built) when the rollout's step
            is not made of scalar operations alone (a call to another function in it), for
            which a caller uses :meth:`vjp_and_states` and :meth:`jvp_at_states`.
        """
        if self._tape_sweep_funs is not None:
            return True
        if not self._tape_possible:
            return False
        t0 = time.perf_counter()
        rollout = self._tape_parts[0]
        try:
            tstep, tvjp, tjvp = self._build_taped_step(rollout)
        except NotImplementedError:
            self._tape_possible = False
            return False
        n, nx, N, m3 = self.n_joints, self.nx, self.n_steps, self._stage_width
        self.n_tape = n_tape = tstep.size1_out(1)
        self._tape_steps = (tstep, tvjp, tjvp)
        # params (input 3 of the step, 5 of its derivatives) is the same at every step
        self._tape_sweep_funs = (
            accumulate("trial_tape_steps", tstep, N, fixed=(3,)),
            accumulate("trial_vjp_tape_sweep", tvjp, N, reverse=True, fixed=(5,),
                       last_only=True),
            accumulate("trial_jvp_tape_sweep", tjvp, N, fixed=(5,), last_only=True),
        )
        x0 = ca.MX.sym("x0", nx)
        u = ca.MX.sym("u_l", N + 1, n)
        d = ca.MX.sym("d", N + 1, n)
        stages = ca.MX.sym("stages", m3, N)
        params = ca.MX.sym("params", self._n_params)
        held = ca.horzcat(u, d).T
        graph = self.tape_graph(x0, held, stages, params)
        forward = ca.Function(
            "trial_tape", [x0, u, d, stages, params], [graph.x, graph.tape],
            ["x0", "u_l", "d", "stages", "params"], ["x", "tape"],
        )
        tape = ca.MX.sym("tape", n_tape, N)
        x_in = ca.MX.sym("x", nx, N + 1)
        w = ca.MX.sym("w", N + 1, n)
        du = ca.MX.sym("du", N + 1, n)
        at = self.tape_graph(x0, held, stages, params, x=x_in, tape=tape)
        names = ["tape", "x", "u_l", "d", "stages", "params"]
        vjp = ca.Function("trial_vjp_tape", [tape, x_in, u, d, stages, params, w],
                          [at.vjp(w.T).T], [*names, "w"], ["JTw"])
        jvp = ca.Function("trial_jvp_tape", [tape, x_in, u, d, stages, params, du],
                          [at.jvp(du.T).T], [*names, "du"], ["Jdu"])
        self.tape_function, self.vjp_tape_function, self.jvp_tape_function = forward, vjp, jvp
        self.tape_build_s = time.perf_counter() - t0
        return True

    def _chained_sweep(self, kind: str, f: ca.Function) -> ca.Function:
        """The tape's reverse (``kind = "vjp"``) or tangent (``"jvp"``) sweep with a second
        recursion ``f`` in the same step (:meth:`TapeGraph.vjp`, :meth:`TapeGraph.jvp`),
        built once per ``f``."""
        key = (kind, f.name())
        if key in self._chained:
            return self._chained[key]
        _, tvjp, tjvp = self._tape_steps
        n, nx = self.n_joints, self.nx
        na = f.size1_in(0)
        step = tvjp if kind == "vjp" else tjvp
        acc = ca.SX.sym("acc", nx + na)
        common = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(1, 6)]
        extra = [ca.SX.sym(f.name_in(i), f.sparsity_in(i))
                 for i in range(1, f.n_in() - (kind == "vjp"))]
        if kind == "vjp":  # the adjoint's step, then f's with (J^T w)_k
            w = ca.SX.sym("w", n)
            lam, g = step(acc[:nx], *common, w)
            a, y = f(acc[nx:], *extra, g)
            fun = ca.Function(f"step_vjp_tape_{f.name()}", [acc, *common, w, *extra],
                              [ca.vertcat(lam, a), g, y], {"cse": True})
            sweep = accumulate(f"trial_vjp_tape_{f.name()}", fun, self.n_steps,
                               reverse=True, fixed=(5,), last_only=True)
        else:  # f's step makes du_k, then the tangent's step with it
            a, du = f(acc[:na], *extra)
            dx, de = step(acc[na:], *common, du)
            fun = ca.Function(f"step_jvp_tape_{f.name()}", [acc, *common, *extra],
                              [ca.vertcat(a, dx), de, du], {"cse": True})
            sweep = accumulate(f"trial_jvp_tape_{f.name()}", fun, self.n_steps, fixed=(5,),
                               last_only=True)
        self._chained[key] = sweep
        return sweep

    def tape_graph(self, x0: ca.MX, held: ca.MX, stages: ca.MX, params: ca.MX, *,
                   x: ca.MX | None = None, tape: ca.MX | None = None) -> TapeGraph:
        """The model's trial with its tape as expressions, for a law to build its whole
        update as one CasADi function (after :meth:`enable_tape`, which must have returned
        True).

        Parameters
        ----------
        x0 : casadi.MX, shape (nx, 1)
            Initial state.
        held : casadi.MX, shape (2 n, N + 1)
            Per sample, u_l and then the torque d held over the step (one column per sample).
        stages : casadi.MX, shape (3 m, N)
            The stage table, one column per step.
        params : casadi.MX, shape (3 n, 1)
            Kp, Kd and the observer gain.
        x, tape : casadi.MX, optional
            The states (nx, N + 1) and the tape (n_tape, N) of a forward sweep at the same
            point; default: the forward sweep's, in the graph.
        """
        if self._tape_sweep_funs is None:
            raise InputError("tape_graph before enable_tape; expected enable_tape() to have "
                             "returned True.")
        forward = self._tape_sweep_funs[0]
        if x is None or tape is None:
            X_next, tape = forward(x0, held[:, : self.n_steps], stages, params)
            x = ca.horzcat(x0, X_next)
        return TapeGraph(self, x, tape, held, stages, params)

    def _build_taped_step(
        self, rollout: RolloutLike
    ) -> tuple[ca.Function, ca.Function, ca.Function]:
        """The RK4 step (x_{k+1}) with its tape, and its adjoint and tangent (those of
        :meth:`_build_step_derivatives`) reading the tape: :func:`_split_at_tape` of one
        CSE'd function with the step, its adjoint and its tangent."""
        n, nx, m3 = self.n_joints, self.nx, self._stage_width
        xs = ca.SX.sym("x", nx)
        acc = ca.SX.sym("acc", rollout.step.size1_in(1))
        held = ca.SX.sym("held", 2 * n)
        st = ca.SX.sym("stages", m3)
        par = ca.SX.sym("params", self._n_params)
        # Differences to the rollout's step: sin and cos of a sum of two angles by the
        # addition theorems (_trig_of_sums), checked against the step below
        step_fun = _trig_of_sums(rollout.step) if rollout.step.is_a("SXFunction") else (
            rollout.step)
        x_next, _, sig = step_fun(xs, acc, held, st, par)
        e = sig[:n]
        dx, du = ca.SX.sym("dx", nx), ca.SX.sym("du", n)
        lam, w = ca.SX.sym("lam_next", nx), ca.SX.sym("w", n)
        u = held[:n]
        tangent = ca.jtimes(ca.vertcat(x_next, e), ca.vertcat(xs, u), ca.vertcat(dx, du))
        grad = ca.gradient(ca.dot(x_next, lam) + ca.dot(e, w), ca.vertcat(xs, u))
        both = ca.Function(
            "step_all", [xs, held, st, par, lam, w, dx, du],
            [ca.densify(x_next), ca.densify(grad[:nx]), ca.densify(grad[nx:]),
             ca.densify(tangent[:nx]), ca.densify(tangent[nx:])], {"cse": True},
        )
        (xi, hi, si, pi, li, wi, dxi, dui), tape, tsym, prim, der = _split_at_tape(
            both, {4, 5, 6, 7}, {1, 2, 3, 4})
        tv = ca.vertcat(*tape) if tape else ca.SX(0, 1)
        ts = ca.vertcat(*tsym) if tsym else ca.SX.sym("tape", 0)
        step = ca.Function(
            "model_step_tape", [xi, hi, si, pi], [prim[0], tv],
            ["x", "held", "stages", "params"], ["x_next", "tape"], {"cse": True},
        )
        vjp = ca.Function(
            "step_vjp_tape", [li, ts, xi, hi, si, pi, wi], [der[1], der[2]],
            ["lam_next", "tape", "x", "held", "stages", "params", "w"], ["lam", "g"],
            {"cse": True},
        )
        jvp = ca.Function(
            "step_jvp_tape", [dxi, ts, xi, hi, si, pi, dui], [der[3], der[4]],
            ["dx", "tape", "x", "held", "stages", "params", "du"], ["dx_next", "de"],
            {"cse": True},
        )
        # the replay must be the step: check the three at a seeded point (a bad reading of
        # an operation refuses the tape rather than changing the products)
        rng = np.random.default_rng(0)
        vals = [0.1 * rng.standard_normal(both.size1_in(i)) for i in range(both.n_in())]
        vals[3] = 1.0 + rng.random(both.size1_in(3))  # gains > 0
        ref = [np.asarray(o, dtype=float).ravel() for o in both(*vals)]
        x_plain = ca.Function("x_next_plain", [xs, acc, held, st, par],
                              [rollout.step(xs, acc, held, st, par)[0]])
        x_ref = np.asarray(x_plain(vals[0], np.zeros(acc.numel()), *vals[1:4]),
                           dtype=float).ravel()
        if np.all(np.isfinite(x_ref)) and not np.allclose(ref[0], x_ref, rtol=1e-12,
                                                         atol=1e-14):
            raise NotImplementedError("the step with the addition theorems differs from "
                                      "the rollout's step at a test point.")
        x_, h_, s_, p_, l_, w_, dx_, du_ = vals
        x_next_t, tape_t = step(x_, h_, s_, p_)
        got = [x_next_t, *vjp(l_, tape_t, x_, h_, s_, p_, w_),
               *jvp(dx_, tape_t, x_, h_, s_, p_, du_)]
        for a, b in zip(ref, got, strict=True):
            b = np.asarray(b, dtype=float).ravel()
            if np.all(np.isfinite(a)) and not np.allclose(b, a, rtol=1e-9, atol=1e-12):
                raise NotImplementedError("the replayed step differs from the step at a test "
                                          "point.")
        return step, vjp, jvp

    def _build_linearisation(
        self, rollout: RolloutLike, args: list, names: list, X: ca.MX, e: ca.MX
    ) -> ca.Function:
        n, nx, N, m3 = self.n_joints, self.nx, self.n_steps, self._stage_width
        xs = ca.SX.sym("x", nx)
        acc = ca.SX.sym("acc", rollout.step.size1_in(1))
        held = ca.SX.sym("held", 2 * n)
        st = ca.SX.sym("stages", m3)
        par = ca.SX.sym("params", self._n_params)
        x_next, _, sig = rollout.step(xs, acc, held, st, par)
        lin = ca.Function(
            "step_linearisation",
            [xs, held, st, par],
            [ca.densify(ca.jacobian(x_next, xs)), ca.densify(ca.jacobian(x_next, held[:n])),
             ca.densify(ca.jacobian(sig[:n], xs))],
            ["x", "held", "stages", "params"],
            ["A", "B", "C"],
            {"cse": True},
        )
        x0, u, d, stages, params = args
        held_cols = ca.horzcat(u, d).T  # (2 n, N + 1)
        A, B, C = lin.map(N)(X[:, :N], held_cols[:, :N], stages, params)
        # the last sample's output map, at the stage of t_N (as the rollout's last signals)
        end = stages[2 * m3 // 3 :, N - 1]
        _, _, C_N = lin(X[:, N], held_cols[:, N], ca.vertcat(end, end, end), params)
        return ca.Function(
            "trial_linearisation", args, [e, A, B, ca.horzcat(C, C_N)], names,
            ["e", "A", "B", "C"],
        )

    # -- evaluation -------------------------------------------------------------------------

    def _args(self, point: TrialPoint, u_l: Any) -> list[np.ndarray]:
        """The inputs in CasADi's column-major layout: a casadi (r, c) matrix is the numpy
        C-contiguous (c, r) array, so (N + 1, n) signals are passed transposed."""
        N, n = self.n_steps, self.n_joints
        u = np.asarray(u_l, dtype=float)
        if u.shape != (N + 1, n):
            raise InputError(f"u_l has shape {u.shape}; expected ({N + 1}, {n}).")
        d = np.asarray(point.d, dtype=float)
        if d.shape != (N + 1, n):
            raise InputError(f"TrialPoint.d has shape {d.shape}; expected ({N + 1}, {n}).")
        stages = np.asarray(point.stages, dtype=float)
        if stages.shape != (N, self._stage_width):
            raise InputError(
                f"TrialPoint.stages has shape {stages.shape}; expected ({N}, {self._stage_width})."
            )
        x0 = np.asarray(point.x0, dtype=float).reshape(-1)
        if x0.size != self.nx:
            raise InputError(f"TrialPoint.x0 has {x0.size} entries; expected nx = {self.nx}.")
        params = np.asarray(point.params, dtype=float).reshape(-1)
        if params.size != self._n_params:
            raise InputError(
                f"TrialPoint.params has {params.size} entries; expected {self._n_params}."
            )
        return [np.ascontiguousarray(a) for a in (x0, u.T, d.T, stages, params)]

    def _vec(self, name: str, v: Any) -> np.ndarray:
        a = np.asarray(v, dtype=float)
        if a.shape != (self.n_steps + 1, self.n_joints):
            raise InputError(
                f"{name} has shape {a.shape}; expected ({self.n_steps + 1}, {self.n_joints})."
            )
        return np.ascontiguousarray(a.T)

    def _call(self, fun: ca.Function, args: list[np.ndarray]) -> list[np.ndarray]:
        """One call through CasADi's buffer interface (no DM conversion); each output is the
        numpy transpose of its casadi shape (a new array per call).

        The buffer (with the function's work vector: megabytes for a trial at N = 6 000) is
        made once per function and thread and reused, rather than allocated per call."""
        return buffered_call(self._buffers, fun, args)

    def error(self, point: TrialPoint, u_l: Any) -> np.ndarray:
        """e = F(u_l), shape (N + 1, n_joints), rad: one trial of the model's loop."""
        return self._call(self._forward, self._args(point, u_l))[0].T

    def states(self, point: TrialPoint, u_l: Any) -> np.ndarray:
        """The model's states (q, dq, z) at the samples, shape (N + 1, nx)."""
        return self._call(self._forward, self._args(point, u_l))[1].T

    def jvp(self, point: TrialPoint, u_l: Any, du: Any) -> np.ndarray:
        r""":math:`J\,\delta u` with :math:`J = \partial F/\partial u_l` at ``u_l``,
        shape (N + 1, n_joints), rad (forward mode)."""
        return self._call(self._jvp, [*self._args(point, u_l), self._vec("du", du)])[1].T

    def vjp(self, point: TrialPoint, u_l: Any, w: Any) -> np.ndarray:
        """:math:`J^T w` at ``u_l``, shape (N + 1, n_joints), rad/(N m) times w's unit
        (reverse mode: one backward sweep through the trial)."""
        return self._call(self._vjp, [*self._args(point, u_l), self._vec("w", w)])[1].T

    def error_and_vjp(self, point: TrialPoint, u_l: Any, w: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(F(u_l), J^T w)`` from one call."""
        e, g, _ = self._call(self._vjp, [*self._args(point, u_l), self._vec("w", w)])
        return e.T, g.T

    def vjp_and_states(self, point: TrialPoint, u_l: Any, w: Any) -> tuple[np.ndarray,
                                                                            np.ndarray]:
        """``(J^T w, x)`` from one call: the VJP and the model's states (q, dq, z) at the
        samples, shape (N + 1, nx), for :meth:`jvp_at_states` at the same point."""
        _, g, x = self._call(self._vjp, [*self._args(point, u_l), self._vec("w", w)])
        return g.T, x.T

    def jvp_at_states(self, point: TrialPoint, u_l: Any, states: Any, du: Any) -> np.ndarray:
        """:meth:`jvp` at ``(point, u_l)`` given the model's states there (from
        :meth:`vjp_and_states` or :meth:`states` at the same point): the tangent sweep
        without the forward one, so a second product at one point costs less than a trial."""
        x = np.asarray(states, dtype=float)
        if x.shape != (self.n_steps + 1, self.nx):
            raise InputError(f"states has shape {x.shape}; expected ({self.n_steps + 1}, "
                             f"{self.nx}).")
        x0, u, d, stages, params = self._args(point, u_l)
        return self._call(self._jvp_states, [np.ascontiguousarray(x.T), u, d, stages, params,
                                             self._vec("du", du)])[0].T

    def vjp_and_tape(self, point: TrialPoint, u_l: Any, w: Any) -> tuple[np.ndarray,
                                                                         TrialTape]:
        """``(J^T w, tape)``: :meth:`vjp` (equal to round-off) by the forward sweep that keeps
        the tape and the reverse sweep that reads it, and the tape for
        :meth:`jvp_from_tape` at the same point (:meth:`enable_tape`)."""
        funs = self._tape_sweeps()
        args = self._args(point, u_l)
        x, tape = self._call(funs[0], args)  # (N + 1, nx), (N, n_tape): one step per row
        g = self._call(funs[1], [tape, x, *args[1:], self._vec("w", w)])[0]
        return g.T, TrialTape(states=x, values=tape)

    def jvp_from_tape(self, point: TrialPoint, u_l: Any, tape: TrialTape, du: Any
                      ) -> np.ndarray:
        """:meth:`jvp` at ``(point, u_l)`` from the tape of :meth:`vjp_and_tape` at the same
        point: the tangent operations and the step's cheap primal ones (no sine, cosine or
        division), equal to :meth:`jvp` to
        round-off."""
        funs = self._tape_sweeps()
        N = self.n_steps
        x = np.asarray(tape.states, dtype=float)
        vals = np.asarray(tape.values, dtype=float)
        if x.shape != (N + 1, self.nx) or vals.shape != (N, self.n_tape):
            raise InputError(f"tape has states {x.shape} and values {vals.shape}; expected "
                             f"({N + 1}, {self.nx}) and ({N}, {self.n_tape}) (a tape of "
                             "vjp_and_tape on this trial map).")
        _, u, d, stages, params = self._args(point, u_l)
        return self._call(funs[2], [np.ascontiguousarray(vals), np.ascontiguousarray(x), u, d,
                                    stages, params, self._vec("du", du)])[0].T

    def _tape_sweeps(self) -> tuple[ca.Function, ca.Function, ca.Function]:
        if not self.enable_tape():
            raise InputError("this trial map's step is not made of scalar operations alone, "
                             "so it has no tape; expected vjp_and_states and jvp_at_states "
                             "for it (TrialMap.enable_tape returned False).")
        if self._tape_funs is None:  # compiled at the first call, not when a law is made
            funs = [self.tape_function, self.vjp_tape_function, self.jvp_tape_function]
            if self.backend == "compiled":
                funs = [compile_and_load(f, SWEEP_CFLAGS, purpose="compile the trial map",
                                         alternative="use backend='vm'")[0] for f in funs]
            self._tape_funs = (funs[0], funs[1], funs[2])
        return self._tape_funs

    def linearise(self, point: TrialPoint, u_l: Any) -> LTVLinearisation:
        """The per-sample linearisation (A_k, B_k, C_k) around the model's trial at ``u_l``."""
        e, A, B, C = self._call(self._lin, self._args(point, u_l))
        N, n, nx = self.n_steps, self.n_joints, self.nx
        # casadi (nx, N nx) column-major = numpy (N nx, nx): block k is rows k nx.., transposed
        A = A.reshape(N, nx, nx).transpose(0, 2, 1)
        B = B.reshape(N, n, nx).transpose(0, 2, 1)
        C = C.reshape(N + 1, nx, n).transpose(0, 2, 1)
        return LTVLinearisation(e=e.T, A=A, B=B, C=C)

    def jacobian_dense(self, point: TrialPoint, u_l: Any) -> np.ndarray:
        """Dense lifted J, shape ((N + 1) n, (N + 1) n), rows and columns sample-major
        (index k n + j): for tests and small N only."""
        N, n = self.n_steps, self.n_joints
        size = (N + 1) * n
        if size > 4000:
            raise InputError(f"jacobian_dense at N = {N} would be {size} x {size}; expected a "
                             "small horizon (at most 4000 rows).")
        cols = []
        for k in range(size):
            v = np.zeros(size)
            v[k] = 1.0
            cols.append(self.jvp(point, u_l, v.reshape(N + 1, n)).reshape(-1))
        return np.array(cols).T
