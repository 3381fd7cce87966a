"""The iterative methods, as generators of steps over a shared state.

Every method works on a `rows` storage (rows.py: `row(i) -> G_i`, the symmetric
throughput A_i F_ij as a float64 vector), the element areas, reflectances and
initial exitances. Each `next()` performs one step (one row of work) and yields
its kind. The driver in solve.py decides when to stop.

Storages without cheap rows (`rows.entry_access` False: the hierarchy, whose
row is a whole product) run *batched*: a session's S shots are one product
G @ X with X the S shooters' unshot (and an indicator channel for ffa), a
session's gathers one product G @ U read at the gatherers (State.shoot_many,
gather_many; docs/solver.md, "Batched sessions").

Bookkeeping (docs/solver.md, "Keeping the interleaving exact"): B radiosity,
U unshot, K credit. After any
sequence of shots and gathers the true residual E + P F B - B equals
P F U - K, with 0 <= K <= P F U, so interleaving never double-counts energy.
"""
from __future__ import annotations

import numpy as np



class State:
    """`active` (n,) bool, optional: the elements that see something (closure.py,
    takes_part). The others (back faces facing the void) cannot gather anything,
    so they are never picked to gather, and what they still have unshot reaches
    (almost) nobody, so the convergence measure leaves it out. Shots and gathers
    themselves, and so the bookkeeping, are the same for every element."""

    def __init__(self, rows, area, rho, emission, active=None):
        self.rows = rows
        self.A = np.asarray(area, float)
        self.rho = np.asarray(rho, float)
        self.E = np.asarray(emission, float)
        n = len(self.A)
        self.active = np.ones(n, bool) if active is None else np.asarray(active, bool)
        if not self.active.any():
            self.active = np.ones(n, bool)
        self._A_active = np.where(self.active, self.A, 0.0)
        self.B = self.E.copy()
        self.U = self.E.copy()
        self.K = np.zeros_like(self.E)
        self.ffa = np.zeros(n)
        self.shots = 0
        self.gathers = 0
        self.emitted = (float((self._A_active[:, None] * self.E).sum())
                        or float((self.A[:, None] * self.E).sum()) or 1.0)
        self._total_area = self.A.sum()
        self._mean_rho = (self.rho * self.A[:, None]).sum(0) / self._total_area

    # -- the two operations -------------------------------------------------
    def shoot(self, i, amount=None):
        """Shoot `amount` (default: all of U_i) from element i to everyone."""
        u = self.U[i].copy() if amount is None else np.asarray(amount, float)
        F_ji = self.rows.row(i) / self.A
        self._receive(self.rho * F_ji[:, None] * u[None, :])
        self.U[i] -= u
        self.ffa += F_ji
        self.shots += 1
        return F_ji

    def _receive(self, d):
        """Light d (n,3) arriving from shots: what gathers already took ahead of
        it (K) is paid back first, the rest adds to B and to the unshot U."""
        if self.K.any():
            s = np.minimum(self.K, d)
            self.K -= s
            d = d - s
        self.B += d
        self.U += d

    def shoot_many(self, idx, amounts=None):
        """Shoot from every element of `idx` at once, `amounts` (k,3) (default: their U),
        with one product: what the sequential shots would send, except that a
        shooter does not re-send, in the same batch, what another just sent it
        (it stays in its U for a later shot). ffa gains every F_ji, as there."""
        idx = np.asarray(idx, np.int64)
        u = self.U[idx].copy() if amounts is None else np.asarray(amounts, float)
        X = np.zeros((len(self.A), 4))
        X[idx, :3] = u            # idx distinct (State.shooters)
        X[idx, 3] = 1.0
        Y = self.rows.times(X) / self.A[:, None]
        self._receive(self.rho * Y[:, :3])
        self.U[idx] -= u
        self.ffa += Y[:, 3]
        self.shots += len(idx)

    def gather_many(self, rs):
        """Every element of `rs` gathers what it is still owed, all from the same U
        (one product): the bookkeeping of `gather`, one gatherer not seeing what
        another of the batch just took."""
        rs = np.asarray(rs, np.int64)
        FU = self.rows.times(self.U)[rs] / self.A[rs, None]
        g = np.maximum(self.rho[rs] * FU - self.K[rs], 0.0)
        self.B[rs] += g
        self.U[rs] += g
        self.K[rs] += g
        self.gathers += len(rs)

    def gather(self, r):
        """Element r takes the first bounce of all unshot energy it is still owed."""
        F_rj = self.rows.row(r) / self.A[r]
        g = np.maximum(self.rho[r] * (F_rj @ self.U) - self.K[r], 0.0)
        self.B[r] += g
        self.U[r] += g
        self.K[r] += g
        self.gathers += 1

    # -- helpers --------------------------------------------------------------
    def shooter(self):
        """The element with the most unshot energy among those that take part."""
        return int(np.argmax(np.abs(self.U).sum(1) * self._A_active))

    def shooters(self, count):
        """The `count` elements with the most unshot energy (as `shooter`), most first;
        those with none are left out unless nothing has any."""
        power = np.abs(self.U).sum(1) * self._A_active
        k = min(count, len(power))
        top = np.argpartition(-power, k - 1)[:k] if k < len(power) else np.arange(len(power))
        top = top[np.argsort(-power[top], kind="stable")]
        return top[power[top] > 0] if power[top[0]] > 0 else top[:1]

    @property
    def batched(self):
        """True on storages whose rows cost a product (entry_access False)."""
        return not getattr(self.rows, "entry_access", True)

    def unshot_fraction(self):
        """Unshot energy of the elements that take part / what they emitted."""
        return float((np.abs(self.U) * self._A_active[:, None]).sum()) / self.emitted

    def ambient(self, i=None):
        """Cohen et al.'s ambient term: rho_i * R * mean unshot, for every element
        (n,3) or for element i alone (3,): overshooting needs one per step."""
        mean_unshot = (self.U * self.A[:, None]).sum(0) / self._total_area
        rho = self.rho if i is None else self.rho[i]
        return rho * (mean_unshot / (1 - self._mean_rho))


def shooting(st: State, batch: int = 1):
    """One shot a step; batched (st.batched), the `batch` largest a product."""
    while True:
        if st.batched:
            idx = st.shooters(batch)
            st.shoot_many(idx)
            yield ("shot", len(idx))
            continue
        st.shoot(st.shooter())
        yield "shot"


def overshooting(st: State, batch: int = 1):
    """Feda & Purgathofer: shoot the unshot plus an estimate of what is still to come.

    The shooter sends U_i + o_i and keeps -o_i as (negative) unshot, so the
    bookkeeping stays exact and the solution still converges; o_i is the
    shooter's share of the ambient term, capped at U_i (an over-relaxation
    factor of at most 2: uncapped, a bright closed room makes the shooter's
    negative remainder the largest again and it shoots forever). Negative
    unshot is shot back as it is.
    """
    while True:
        if st.batched:
            idx = st.shooters(batch)
            o = np.clip(st.ambient()[idx], 0.0, np.maximum(st.U[idx], 0.0))
            st.shoot_many(idx, st.U[idx] + o)
            yield ("shot", len(idx))
            continue
        i = st.shooter()
        o = np.clip(st.ambient(i), 0.0, np.maximum(st.U[i], 0.0))
        st.shoot(i, st.U[i] + o)
        yield "shot"


def shoot_session(st: State, shots):
    """A session's shots, each from the largest unshot; returns the shooters.

    ffa restarts at 0 so that it covers this session only (least_covered).
    """
    st.ffa[:] = 0.0
    if st.batched:
        idx = st.shooters(shots)
        st.shoot_many(idx)
        yield ("shot", len(idx))
        return idx
    shooters = []
    for _ in range(shots):
        i = st.shooter()
        st.shoot(i)
        shooters.append(i)
        yield "shot"
    return shooters


def least_covered(st: State, shooters, can_gather, count):
    """The `count` elements with the smallest covered form factor sum (ffa) this
    session, least first; shooters and black elements never gather."""
    covered = st.ffa.copy()
    covered[shooters] = np.inf
    covered[~can_gather] = np.inf
    g = min(count, int(np.isfinite(covered).sum()))
    if g <= 0:
        return np.zeros(0, int)
    picks = np.argpartition(covered, g - 1)[:g] if g < len(covered) else np.arange(len(covered))
    return picks[np.argsort(covered[picks], kind="stable")]


def interleaved(st: State, shots_per_session: int, gathers_per_session: int):
    """Wu & Wang: S shots, then G gathers at the least covered elements."""
    can_gather = (st.rho.sum(1) > 0) & st.active
    while True:
        shooters = yield from shoot_session(st, shots_per_session)
        yield from gather_session(st, least_covered(st, shooters, can_gather, gathers_per_session))


def gather_session(st: State, picks):
    """The gathers at `picks`: one step each, or batched one product for all."""
    if st.batched:
        if len(picks):
            st.gather_many(picks)
            yield ("gather", len(picks))
        return
    for r in picks:
        st.gather(int(r))
        yield "gather"


def _log_gain(st, before, floor):
    """Area-weighted rise of log B: the perceived (relative) improvement."""
    return float((st.A[:, None] * (np.log(st.B + floor) - np.log(before + floor))).sum())


def auto_balance(st: State, shots_per_session: int, gathers_per_session: int):
    """Interleaving with the session balance chosen on the fly.

    The paper leaves the ratio of shots to gathers open. Each session here
    measures what a shot and what a gather bought, per step (both cost one
    row): the area-weighted rise of log B, i.e. of perceived brightness, the
    quantity p-error measures. The next session's gathers scale by the
    ratio of the two (within x0.5..x2, between 1 and S), so the balance
    settles where the last gather is worth the last shot. Batched (st.batched)
    a whole session costs one product, so the gains compared are per session.
    """
    S = max(1, shots_per_session)
    G = max(1, min(gathers_per_session, S))
    can_gather = (st.rho.sum(1) > 0) & st.active
    st.balance = []
    while True:
        floor = 1e-3 * (st.B * st.A[:, None]).sum(0) / st.A.sum()
        before = st.B.copy()
        shooters = yield from shoot_session(st, S)
        per = 1 if st.batched else None      # batched: a session is one product, whatever its size
        shot_gain = _log_gain(st, before, floor) / (per or S)
        picks = least_covered(st, shooters, can_gather, G)
        if len(picks) == 0:
            continue
        before = st.B.copy()
        yield from gather_session(st, picks)
        gather_gain = _log_gain(st, before, floor) / (per or len(picks))
        ratio = gather_gain / shot_gain if shot_gain > 0 else 2.0
        G = int(np.clip(round(G * np.clip(ratio, 0.5, 2.0)), 1, S))
        st.balance.append((S, len(picks), shot_gain, gather_gain))


def gathering(st: State):
    """Gauss-Seidel sweeps; U holds each element's change at its last update.

    With the whole matrix in memory the storage sweeps by blocks of rows
    (Jacobi inside a block, Gauss-Seidel between blocks; sweeps.py): one
    matrix product per block instead of a Python step per row.
    """
    n = len(st.A)
    if st.rows.whole:
        yield from st.rows.sweeps(st)          # endless; it sets U itself
    st.U = st.E.copy()
    while True:
        for i in range(n):
            F_ij = st.rows.row(i) / st.A[i]
            new = st.E[i] + st.rho[i] * (F_ij @ st.B)
            st.U[i] = new - st.B[i]
            st.B[i] = new
            st.gathers += 1
            yield "gather"


def exact(F, rho, emission):
    """Dense direct solve of (I - P F) B = E, per channel."""
    n = len(F)
    B = np.empty_like(np.asarray(emission, float))
    for c in range(B.shape[1]):
        M = np.eye(n) - rho[:, c:c + 1] * F
        B[:, c] = np.linalg.solve(M, emission[:, c])
    return B


def make_steps(method, st: State, shots_per_session=100, gathers_per_session=25):
    if method == "shooting":
        return shooting(st, shots_per_session)
    if method == "overshooting":
        return overshooting(st, shots_per_session)
    if method == "interleaved":
        return interleaved(st, shots_per_session, gathers_per_session)
    if method == "gathering":
        return gathering(st)
    if method == "auto":
        # With the whole matrix in memory, block Gauss-Seidel reaches 1% in a
        # fraction of the progressive methods' time (benchmarks/README.md);
        # without it, interleaving with the measured balance.
        if st.rows.whole:
            st.auto_choice = "gathering"
            return gathering(st)
        st.auto_choice = "auto_balance"
        return auto_balance(st, shots_per_session, gathers_per_session)
    raise ValueError(f"{method!r} is not an iterative method")
