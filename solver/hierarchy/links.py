"""Links between tree nodes, made by refinement from the root's pair with itself.

A link (p, q) stands for every element pair (i in p, j in q), both ways (the
throughput G is symmetric, so one link serves both directions and reciprocity
holds exactly). A candidate pair is

- dropped when nothing can pass: p and q in one plane, or one wholly behind
  the other's plane, or every member of one facing away from every point of
  the other (its normal cone against the spread of directions between the two
  bounding spheres);
- accepted as a cluster link when the two ends face each other (the centres
  do, and members past the horizon are weighed by the oracle), the pair is
  well separated, (R_p + R_q) / r < theta, and what it may move, the BF
  oracle's m = rho_q B_p F_qp / B_q times (ratio^2 + the horizon term), is
  under `tol`. Its visibility is the free fraction of a few rays between
  members drawn by open area (more when the answer is all-or-nothing and
  matters); a partly visible link whose m min(V, 1 - V) is over `tol` times
  `shadow_factor` is refined instead (the link gives all its members one V,
  so where its shadow falls whole on a receiver that receiver is off by up
  to m max(V, 1 - V): a bound on the link's mean is not one on its receivers);
  the deciding rays' V of the links kept is biased by the decision
  (KEPT_RULE "fresh" takes it from rays drawn after; not the default);
- dropped, when the oracle alone refused a well separated pair and every
  one of its rays is blocked (the shaft test: a lamp and the rooms behind
  its walls), unless an end is a cluster of members apart (apart.py);
- refined otherwise: the larger end (a cluster of members apart first) is
  replaced by its two children;
- handed to the element form factors (transport/formfactor.py) when both are
  single elements: the same tiers, near-field quadrature and rays as the
  full matrix, so at the leaves the hierarchy is the matrix.

Candidates are processed in vectorised chunks from a stack (children pairs of
a chunk are the next chunk), so the pairs in memory stay a few chunks deep.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..scene import SceneError
from ..transport.kernels import AVAILABLE
from . import link_kernels as lk
from .blockers import Blockers
from .link_rays import Sampler, ray_points

AGAIN = 2                 # an all-or-nothing answer that matters gets this many times the rays again
                          # (4 gave the same errors on the Cornell box: 0.58% and 1.54% against 0.55% and 1.57%)
BLOCKED_RAYS = 64         # rays more for a link all of whose rays were blocked, when a gap would matter
CONFIRM_ROUNDS = (8, 16, 40)   # ... cast in these rounds, stopping at a free ray (they sum to BLOCKED_RAYS)
CHUNK = 1 << 18           # candidate pairs per vectorised round (the pending ones, int32, stay a few
                          # chunks a level deep: ~80 MB at 200k where 1 << 20 pairs in int64 took ~600 MB)
CLUSTER_LINK_BYTES = 12   # as stored (Links): two int32 ids, a float32 factor (the separation is the
                          # node centres', `separations`: stored, its 12 bytes were half the links' memory)
ELEMENT_LINK_BYTES = 12   # two int32 ids, a float32 G
# How an accepted link's kept V is kept clear of the decision that kept it
# (benchmarks/README.md, "The kept links' bias"): "fresh", the V of a link that
# the partial rule could have refined, and did not, comes from `rays` new rays
# (independent of the answer that decided it); "thresholds", the extra rays'
# thresholds at the partial rule's (tol * shadow_factor * k) instead of tol * k;
# "none", neither. "none" stays the default: "fresh" is unbiased per link and
# better at 10k, but at 50k the floor's per-element error against the full
# matrix went from 2.09% to 2.70% (main is bright there, and the dropped links'
# darkness was part of what balanced it). The benchmarks set the others.
KEPT_RULE = "none"
PAIR_CHUNK = 1 << 16      # element pairs per form-factor call
STREAM_PAIRS = 1 << 13    # element pairs per chunk computed during the refinement (_PairStream)


@dataclass
class Links:
    p: np.ndarray              # (L,) node ids, cluster links
    q: np.ndarray
    coef: np.ndarray           # (L,) V / pi
    a: np.ndarray              # (K,) element pairs a < b
    b: np.ndarray
    g: np.ndarray              # (K,) G_ab
    stats: dict = field(default_factory=dict)

    @property
    def nbytes(self) -> int:
        return sum(x.nbytes for x in (self.p, self.q, self.coef, self.a, self.b, self.g))


def separations(centre, p, q):
    """(L,3) float32 centre[q] - centre[p] of cluster links (p, q): the transfer's
    d, recomputed from the tree's node centres where it is needed rather than
    stored with every link (product_kernels.transfer rounds it to float32 the
    same way, so the product is the one a stored float32 copy gave, bit for bit)."""
    return (centre[q] - centre[p]).astype(np.float32)


def _angle(u, v):
    return np.arccos(np.clip(np.einsum("ij,ij->i", u, v), -1.0, 1.0))


def _behind(tree, p, q, eps, planar):
    """p planar and all of q behind or on p's plane (per pair); `planar` (N,)
    the nodes' flags (Tree.planar), so only pairs with a planar p pay."""
    out = np.zeros(len(p), bool)
    k = np.flatnonzero(planar[p])
    if len(k):
        out[k] = _behind_planar(tree, p[k], q[k], eps)
    return out


def _behind_planar(tree, p, q, eps):
    m = tree.normal[p]
    lo_q, hi_q = tree.extent(q, m)
    dot = np.einsum("ij,ij->i", m, tree.normal[q])
    flat_q = tree.cone[q] <= 1e-6
    same = flat_q & (dot >= 1 - 1e-12)
    opp = flat_q & (dot <= -1 + 1e-12)
    hi_q = np.where(same, tree.slab[q, 1], np.where(opp, -tree.slab[q, 0], hi_q))
    return hi_q <= tree.slab[p, 1] + eps


def _link_error(tree, p, q, r, ap, aq, spread):
    """The relative exitance a link can move at either end: rho_q B_p F_qp / B_q
    and back, with the form factors bounded by the cones (the BF oracle of
    Hanrahan et al., relative to the receiver's own exitance)."""
    cp = np.cos(np.clip(ap - tree.cone[p] - spread, 0, np.pi / 2))
    cq = np.cos(np.clip(aq - tree.cone[q] - spread, 0, np.pi / 2))
    k = cp * cq / (np.pi * np.maximum(r * r, 1e-300))
    to_q = tree.rho[q] * tree.bmax[p] * tree.area[p] * k / np.maximum(tree.bmin[q], 1e-300)
    to_p = tree.rho[p] * tree.bmax[q] * tree.area[q] * k / np.maximum(tree.bmin[p], 1e-300)
    return np.minimum(np.maximum(to_q, to_p), 1e30)


def _classify_numpy(tree, P, Q, leaf, planar, eps, theta, tol):
    """What becomes of each candidate pair (P, Q): a code (link_kernels' DROP
    ... SPLIT), why it is refined (NEAR, FACING, ERROR) and what it may move
    (the oracle's m; 0 for culled and element pairs and for pairs too close
    for a link, ratio >= theta, whose m nobody reads). The rules are the
    module docstring's; the compiled `link_kernels.classify` is the same, one
    pair at a time."""
    n = len(P)
    code = np.full(n, lk.SPLIT, np.int8)
    reason = np.full(n, lk.ERROR, np.int8)
    moves = np.zeros(n)
    s = P == Q
    code[s] = np.where(leaf[P[s]] | planar[P[s]], lk.DROP, lk.SELF)
    o = np.flatnonzero(~s)
    p, q = P[o], Q[o]
    cull = _behind(tree, p, q, eps, planar) | _behind(tree, q, p, eps, planar)
    d = tree.centre[q] - tree.centre[p]
    r = np.linalg.norm(d, axis=1)
    ratio = (tree.radius[p] + tree.radius[q]) / np.maximum(r, 1e-300)
    dh = d / np.maximum(r, 1e-300)[:, None]
    spread = np.where(ratio < 1, np.arcsin(np.minimum(ratio, 1.0)), np.pi / 2)
    ap = _angle(tree.normal[p], dh)
    aq = _angle(tree.normal[q], -dh)
    far = ratio < 1
    cull |= far & ((ap - tree.cone[p] - spread > np.pi / 2) | (aq - tree.cone[q] - spread > np.pi / 2))
    # facing margins: > 0 when every member faces every point of the other end
    mp = np.pi / 2 - ap - tree.cone[p] - spread
    mq = np.pi / 2 - aq - tree.cone[q] - spread
    # a grazing pair (the centres face each other, some members may not): the
    # linear cosine then counts a little light from behind a member's horizon,
    # at most the margin's sine of what the link carries; the oracle weighs it
    graze = np.sin(np.maximum(-mp, 0)) + np.sin(np.maximum(-mq, 0))
    front = far & (ap + tree.cone[p] < np.pi / 2) & (aq + tree.cone[q] < np.pi / 2) & (graze < 0.5)
    both = leaf[p] & leaf[q]
    mv = _link_error(tree, p, q, r, ap, aq, spread)
    # both ends resolved: neither is a cluster of members clustered apart
    # (apart.py), whose few odd members may see what the rest cannot
    resolved = (leaf[p] | ~tree.apart[p]) & (leaf[q] | ~tree.apart[q])
    rr = np.minimum(ratio, 1.0)           # above 1 the pair is refused anyway (and r may be 0)
    accept = front & (ratio < theta) & (mv * (rr * rr + graze) < tol)
    c = np.where(resolved & (ratio < theta), lk.SHAFT, lk.SPLIT)
    c = np.where(accept, lk.ACCEPT, c)
    c = np.where(both, lk.ELEM, c)
    code[o] = np.where(cull, lk.CULL, c)
    reason[o] = np.where(ratio >= theta, lk.NEAR, np.where(~front, lk.FACING, lk.ERROR))
    # nobody reads the m of a culled pair, an element pair or one refined as too close (ratio >= theta)
    moves[o] = np.where(cull | both | (ratio >= theta), 0.0, mv)
    return code, reason, moves


def _classify(tree, P, Q, leaf, planar, eps, theta, tol, vis=None, fields=None):
    """`vis` (Visibility): the compiled pass is cut into one part per ray
    thread (it releases the GIL; each pair's answer is its own). `fields`:
    link_kernels.node_fields of the tree (made here when None)."""
    if not AVAILABLE:
        return _classify_numpy(tree, P, Q, leaf, planar, eps, theta, tol)
    n = len(P)
    code, reason, moves = np.empty(n, np.int8), np.empty(n, np.int8), np.empty(n)
    F = lk.node_fields(tree, leaf, planar) if fields is None else fields

    def run(lo, hi):
        lk.classify(P[lo:hi], Q[lo:hi], F, eps, theta, tol, code[lo:hi], reason[lo:hi], moves[lo:hi])
    if vis is None or vis.threads == 1 or n < 4096:
        run(0, n)
    else:
        per = -(-n // vis.threads)
        vis.map(lambda lo: run(lo, min(n, lo + per)), range(0, n, per))
    return code, reason, moves


def refine(tree, ff, theta=0.5, tol=5e-4, rays=4, seed=0, max_bytes=None, progress=None, prove_closed=True,
           stop_early=True, shadow_factor=1.0, record=None):
    """Links for the whole scene. `ff`: the element form factors (FormFactors),
    which also give the ray end points; `tree` carries the exitance estimates
    (Tree.with_estimates); theta, tol and rays as in the module docstring
    (SolveOptions link_theta, link_tolerance, link_rays; `shadow_factor`
    link_shadow_factor). Returns Links.
    `progress(stats)`, called once per round with the counts so far: True
    stops the refinement, which then returns None (nothing is kept).
    `prove_closed`: pairs that blockers.py proves closed cast no rays (their
    rays would all be blocked: the same links, fewer rays). `stop_early`: a
    shaft test's rays stop at its first free one (only "any free?" decides it:
    the same links, fewer rays). `record(what, ip, iq, mv, free, k, refined)`,
    when given, sees each round's shaft tests ("shaft") and accepted links
    ("link") as decided (benchmarks.links_bias)."""
    vis = ff.vis
    eps = 1e-7 * ff.el.diagonal
    leaf = tree.child[:, 0] < 0
    planar = tree.planar(np.arange(tree.n_nodes), eps)
    sample = Sampler(tree, ff, vis, seed)
    fields = lk.node_fields(tree, leaf, planar) if AVAILABLE else None
    blockers = Blockers(tree, ff.el, ray_points(ff, sample.ends)) if prove_closed else None

    def proved(ip, iq, ask, name):
        """(m,) bool: the links `ask` whose shafts blockers.py proves closed, counted
        under `name`. Asked only of links all of whose first rays were blocked and
        that would get more (the proof costs about what a few rays do)."""
        c = np.zeros(len(ip), bool)
        if blockers is not None and ask.any():
            a, b = ip[ask], iq[ask]
            per = -(-len(a) // vis.threads)              # the kernel releases the GIL: one part a thread
            parts = vis.map(lambda lo: blockers.closed(a[lo:lo + per], b[lo:lo + per]), range(0, len(a), per))
            c[ask] = np.concatenate(parts)
            stats[name] += int(c.sum())
        return c

    def cast(ip, iq, n, closed, why, any_free=False):
        """sample() for links with shafts `closed` proved blocked: their rays are
        drawn (the counter stays that of a run without the proof) but not traced,
        and count as blocked; only the traced ones go to the report's counts.
        `any_free`: a shaft test (sample's rounds that stop at a free ray)."""
        free, k, traced = sample(ip, iq, n, closed, any_free and stop_early)
        stats[why] += traced
        stats["rays"] += traced
        return free, k

    def more(ip, iq, free, k, again, n, why, closed, any_free=False):
        """n more rays for the links `again`, merged into their free fraction and
        count; `why` names the report's ray count they add to."""
        if again.any():
            f2, k2 = cast(ip[again], iq[again], n, closed[again], why, any_free)
            free[again] = (free[again] * k[again] + f2 * k2) / (k[again] + k2)
            k[again] += k2

    def confirm_blocked(ip, iq, free, k, mv, why, closed, any_free=False, more_tol=tol):
        """BLOCKED_RAYS more for links all of whose rays were blocked and for
        which a gap would matter (mv > tol k), in rounds that stop at the first
        free ray: the same rule (dropped only if every ray is blocked) as all
        at once, but a shaft that has a gap (a third of them, through doors)
        is told in the first round or two."""
        todo = (free == 0) & (mv > more_tol * k)
        for n in CONFIRM_ROUNDS:
            if not todo.any():
                break
            more(ip, iq, free, k, todo, n, why, closed, any_free)
            todo &= free == 0

    # what an accepted link's extra rays and proofs are weighed against (tol k)
    link_tol = tol * shadow_factor if KEPT_RULE == "thresholds" else tol

    def _fresh(ip, iq, mv, free, partial, asked):
        """The kept V of links the partial rule could have refined (m / 2 over
        tol * shadow_factor) and did not, from `rays` new rays. Which answers
        are kept depends on the answer: of a link with V = 0.3 and 4 rays, the
        all-blocked answers (24%) are dropped and the mid ones refined, so the
        kept answers average under V (benchmarks/README.md, "The kept links'
        bias"). Rays drawn after the decision do not depend on it, so their
        mean is V whatever was decided. Left as decided: links `asked` (all
        first rays blocked, a gap would matter: offered to the proof, then
        given AGAIN and BLOCKED_RAYS more) that stayed all blocked, whether
        proved closed or traced: so the proof changes no link here either."""
        redo = ~partial & (mv > 2 * tol * shadow_factor) & ~(asked & (free == 0))
        if redo.any():
            free[redo] = cast(ip[redo], iq[redo], rays, None, "rays_links_fresh")[0]
            stats["links_fresh"] += int(redo.sum())

    out_p, out_q, out_c = _Parts(), _Parts(), _Parts()
    pairs = _PairStream(ff)
    queue = [(np.zeros(1, np.int32), np.zeros(1, np.int32))]
    stats = {"candidates": 0, "culled": 0, "occluded": 0, "partial_refined": 0, "rays": 0,
             "refined_near": 0, "refined_facing": 0, "refined_error": 0,
             # rays by what they were cast for (they sum to "rays")
             "rays_shafts": 0, "rays_shafts_confirm": 0, "rays_links": 0, "rays_links_again": 0,
             "rays_links_confirm": 0, "rays_links_fresh": 0,
             # kept links whose V came from fresh rays (KEPT_RULE "fresh")
             "links_fresh": 0,
             # pairs whose shaft blockers.py proved closed (no rays traced for them)
             "shafts_closed": 0, "links_closed": 0}
    while queue:
        if progress is not None and progress(stats):
            return None
        P, Q = queue.pop()
        if len(P) > CHUNK:
            for lo in range(0, len(P), CHUNK):
                queue.append((P[lo:lo + CHUNK], Q[lo:lo + CHUNK]))
            continue
        stats["candidates"] += len(P)
        code, reason, moves = _classify(tree, P, Q, leaf, planar, eps, theta, tol, vis, fields)
        new_p, new_q = [], []
        # ---- a node with itself: its members' mutual exchange
        k = P[code == lk.SELF]
        if len(k):
            c0, c1 = tree.child[k, 0], tree.child[k, 1]
            new_p += [c0, c1, c0]
            new_q += [c0, c1, c1]
        stats["culled"] += int((code == lk.CULL).sum())
        # a well separated pair the oracle refuses only for what it might carry:
        # if every one of many rays is blocked, nothing passes (a lamp and the
        # rooms behind its walls), so it is dropped rather than refined
        # (not across a cluster of members apart: a few of them may see what the rest cannot)
        shaft = np.flatnonzero(code == lk.SHAFT)
        if len(shaft):
            ip, iq = P[shaft], Q[shaft]
            free, k = cast(ip, iq, rays, None, "rays_shafts", any_free=True)
            closed = proved(ip, iq, (free == 0) & (moves[shaft] > tol * k), "shafts_closed")
            confirm_blocked(ip, iq, free, k, moves[shaft], "rays_shafts_confirm", closed, any_free=True)
            blocked = free == 0
            if record is not None:
                record("shaft", ip, iq, moves[shaft], free.copy(), k.copy(), ~blocked)
            stats["occluded"] += int(blocked.sum())
            code[shaft] = np.where(blocked, lk.CULL, lk.SPLIT)
        split = code == lk.SPLIT
        # why pairs were refined, first reason only (the report's link stats)
        for name, r in (("refined_near", lk.NEAR), ("refined_facing", lk.FACING), ("refined_error", lk.ERROR)):
            stats[name] += int((split & (reason == r)).sum())
        # ---- element pairs: the matrix's own form factors
        elem = code == lk.ELEM
        if elem.any():
            ea, eb = tree.order[tree.lo[P[elem]]], tree.order[tree.lo[Q[elem]]]
            pairs.add(np.minimum(ea, eb).astype(np.int32), np.maximum(ea, eb).astype(np.int32))
        # ---- cluster links: visibility from a few rays between random members
        accept = np.flatnonzero(code == lk.ACCEPT)
        if len(accept):
            ip, iq = P[accept], Q[accept]
            mv = moves[accept]
            free, k = cast(ip, iq, rays, None, "rays_links")
            asked = (free == 0) & (mv > link_tol * k)
            closed = proved(ip, iq, asked, "links_closed")
            # an all-or-nothing answer that could matter gets AGAIN times the rays:
            # a shadow over a fifth of a cluster escapes 4 rays 41% of the time
            more(ip, iq, free, k, ((free == 0) | (free == 1)) & (mv > link_tol * k), AGAIN * rays,
                 "rays_links_again", closed)
            # still all blocked, and a gap would matter: BLOCKED_RAYS more before believing it
            confirm_blocked(ip, iq, free, k, mv, "rays_links_confirm", closed, more_tol=link_tol)
            # a partly visible link moves up to mv * min(V, 1 - V) wrongly on average,
            # and up to mv * max(V, 1 - V) at a receiver its shadow covers whole:
            # held at tol * shadow_factor (0.1 by default: benchmarks/README.md,
            # "The links' error per receiver"). One
            # that all its rays (up to AGAIN + 1 times as many, then BLOCKED_RAYS more) found
            # blocked is taken as blocked: refining those took a lamp's links
            # through every wall of a building down to single elements.
            partial = (free > 0) & (mv * np.minimum(free, 1 - free) > tol * shadow_factor)
            if KEPT_RULE == "fresh":
                _fresh(ip, iq, mv, free, partial, asked)
            keep = (free > 0) & ~partial
            if record is not None:
                record("link", ip, iq, mv, free.copy(), k.copy(), partial)
            stats["occluded"] += int((free == 0).sum())
            stats["partial_refined"] += int(partial.sum())
            # stored compact as they come (Links' types): the links of a round
            out_p.append(ip[keep].astype(np.int32))
            out_q.append(iq[keep].astype(np.int32))
            out_c.append((free[keep] / np.pi).astype(np.float32))
            split[accept[partial]] = True
        # ---- refine the larger end (a leaf end stays)
        if split.any():
            sp_, sq_ = P[split], Q[split]
            # the larger end, or the end that must come down to its members
            must_p = ~leaf[sp_] & tree.apart[sp_]
            must_q = ~leaf[sq_] & tree.apart[sq_]
            larger = tree.radius[sp_] >= tree.radius[sq_]
            first = ~leaf[sp_] & (leaf[sq_] | np.where(must_p != must_q, must_p, larger))
            a, b = sp_[first], sq_[first]
            new_p += [tree.child[a, 0], tree.child[a, 1]]
            new_q += [b, b]
            a, b = sp_[~first], sq_[~first]
            new_p += [a, a]
            new_q += [tree.child[b, 0], tree.child[b, 1]]
        if new_p:
            NP, NQ = np.concatenate(new_p).astype(np.int32), np.concatenate(new_q).astype(np.int32)
            if len(NP):
                queue.append((NP, NQ))
        if max_bytes is not None:
            held = CLUSTER_LINK_BYTES * sum(len(x) for x in out_p) + ELEMENT_LINK_BYTES * pairs.count
            if held > max_bytes:
                raise SceneError(
                    f"the hierarchy's links need more than the memory budget ({max_bytes / 2**20:,.0f} MB) "
                    f"after {stats['candidates']:,} pairs: use a larger Max Element Size or a larger budget")
    # the element pairs not yet computed, in batches with the same stop check between them
    got = pairs.finish(None if progress is None else (lambda: progress(stats)))
    if got is None:
        return None
    a, b, g = got
    stats["element_pairs"] = pairs.count
    links = Links(p=_drain(out_p, np.int32), q=_drain(out_q, np.int32), coef=_drain(out_c, np.float32),
                  a=a, b=b, g=g, stats=stats)
    stats["cluster_links"] = int(len(links.p))
    stats["element_links"] = int(len(links.a))
    return links


MERGE_BYTES = 8 << 20     # a list's small trailing parts are merged into one array at this size


class _Parts(list):
    """The arrays of each round, in order; the small ones merged into one array
    as they reach MERGE_BYTES. A round's links (often under the allocator's
    1 MB mmap threshold, allocator.py) come from the heap, where what is freed
    stays resident: at 200k, draining 400 MB of such parts into the final
    arrays held both (+220 MB at the links' end). Merged, they are mapped on
    their own and returned when freed; the same arrays end to end."""

    def append(self, x):
        super().append(x)
        k, small = len(self), 0
        while k > 0 and self[k - 1].nbytes < MERGE_BYTES:
            k -= 1
            small += self[k].nbytes
        if small >= MERGE_BYTES and len(self) - k > 1:
            self[k:] = [np.concatenate(self[k:])]


def _drain(parts, dtype, tail=()):
    """The arrays of list `parts` end to end, emptying the list as it copies:
    the peak is the result and one part (a concatenation holds both whole)."""
    out = np.empty((sum(len(x) for x in parts),) + tail, dtype)
    pos = 0
    while parts:
        x = parts.pop(0)
        out[pos:pos + len(x)] = x
        pos += len(x)
    return out


class _PairStream:
    """The element pairs' G, computed while the refinement goes on.

    The refinement's own numpy runs on the calling thread between its calls
    on the ray threads, which then wait (at 50k, 5 of the links' 41 CPU-seconds).
    Element pairs known so far go to the same pool in chunks of STREAM_PAIRS,
    at most one a ray thread in flight, so a call of the refinement waits
    behind one chunk at most and the threads have work while it is busy; the
    rest are computed at the end, as before. Each pair's G depends on the pair
    only (element_pairs), so the values and their order are those of all
    pairs computed at the end; each chunk is compacted to its nonzero pairs
    as it is collected (12 bytes a pair kept)."""

    def __init__(self, ff):
        self.ff = ff
        self.threads = ff.vis.threads
        self.wait_a, self.wait_b = [], []         # pairs not yet handed out, in order
        self.waiting = 0
        self.count = 0                            # every pair added
        self.streamed = 0                         # of which handed out during the refinement
        self.flight = []                          # futures of the chunks handed out, in order
        self.out_a, self.out_b, self.out_g = _Parts(), _Parts(), _Parts()

    def add(self, a, b):
        self.wait_a.append(a)
        self.wait_b.append(b)
        self.waiting += len(a)
        self.count += len(a)
        if self.threads == 1:
            return
        self._collect(block=False)
        while self.waiting >= STREAM_PAIRS and len(self.flight) < self.threads:
            ia, ib = self._take(STREAM_PAIRS)
            self.streamed += len(ia)
            self.flight.append(self.ff.vis.pool().submit(_nonzero_pairs, self.ff, ia, ib))

    def _take(self, k):
        """The first k waiting pairs."""
        ta, tb, got = [], [], 0
        while got < k:
            a, b, need = self.wait_a[0], self.wait_b[0], k - got
            if len(a) <= need:
                del self.wait_a[0], self.wait_b[0]
            else:
                self.wait_a[0], self.wait_b[0] = a[need:], b[need:]
                a, b = a[:need], b[:need]
            ta.append(a)
            tb.append(b)
            got += len(a)
        self.waiting -= got
        return np.concatenate(ta), np.concatenate(tb)

    def _collect(self, block):
        """The finished chunks at the front of the flight, in order (all of them if `block`)."""
        while self.flight and (block or self.flight[0].done()):
            a, b, g = self.flight.pop(0).result()
            self.out_a.append(a)
            self.out_b.append(b)
            self.out_g.append(g)

    def finish(self, stop=None):
        """(a, b, g) of the nonzero pairs, in the order added; None if `stop()` said so."""
        self._collect(block=True)
        a = np.concatenate(self.wait_a) if self.wait_a else np.zeros(0, np.int32)
        b = np.concatenate(self.wait_b) if self.wait_b else np.zeros(0, np.int32)
        self.wait_a, self.wait_b = [], []
        g = element_pairs(self.ff, a, b, stop=stop, dtype=np.float32)
        if g is None or (stop is not None and stop()):      # asked even when nothing was left to compute
            return None
        nz = g != 0
        for parts, x in ((self.out_a, a), (self.out_b, b), (self.out_g, g)):
            parts.append(x[nz])
        del a, b, g, nz
        # compact: 12 bytes an element link (two int32 ids, G float32 as computed)
        return _drain(self.out_a, np.int32), _drain(self.out_b, np.int32), _drain(self.out_g, np.float32)


def _nonzero_pairs(ff, a, b):
    """(a, b, G) of the pairs with G != 0 (a chunk of _PairStream, on a ray thread)."""
    g = np.empty(len(a), np.float32)
    g[:] = _pair_g(ff, a, b)
    nz = g != 0
    return a[nz], b[nz], g[nz]


def _pair_g(ff, ia, ib):
    """G (float32, the float64 quadratures rounded) of element pairs ia < ib."""
    return ff._pairs(ia[:, None], ib[:, None], ff._f[:, ia, None], ff._f[:, ib, None])[:, 0]


def element_pairs(ff, a, b, stop=None, dtype=np.float64):
    """G_ab for element pairs (a < b) by the full matrix's rules (float64, stored
    as `dtype`), in chunks on the ray threads (the matrix computes its blocks the
    same way). `stop()`, asked on this thread between batches of chunks: True returns None."""
    g = np.zeros(len(a), dtype)

    def run(lo):
        ia, ib = a[lo:lo + PAIR_CHUNK], b[lo:lo + PAIR_CHUNK]
        g[lo:lo + PAIR_CHUNK] = _pair_g(ff, ia, ib)
    starts = list(range(0, len(a), PAIR_CHUNK))
    per = 4 * ff.vis.threads                      # chunks between two stop checks
    for k in range(0, len(starts), per):
        if stop is not None and stop():
            return None
        ff.vis.map(run, starts[k:k + per])
    return g
