"""Where each corner of an original mesh went through the modifier stack.

Cycles writes a colour-attribute bake of an object with Subdivision Surface,
Bevel, Mirror, ... onto the object's own mesh: each corner of the evaluated mesh
whose vertex and face trace back to an original vertex and face (the mesh's
CD_ORIGINDEX layers) gives its value to that original corner, the first
evaluated triangle winning (``bake_targets_populate_pixels_color_attributes`` in
Blender's ``object_bake_api.cc``). Python cannot read CD_ORIGINDEX: it is not a
generic attribute, and neither ``Mesh.attributes`` nor ``Object.to_mesh(
preserve_all_data_layers=True)`` nor BMesh layers expose it (checked on Blender
5.0's evaluated meshes).

So the origins are carried by attributes of our own, which every modifier that
keeps track of its input propagates like any other attribute:

* ``ORIGIN_FACE`` (FACE, INT): original face index + 1. Faces are copied, never
  blended, by Subdivision Surface, Bevel, Solidify, Array, Mirror, Weld, ...;
  0 marks faces from elsewhere (a Boolean's cutter, geometry nodes).
* ``ORIGIN_CORNER`` (CORNER, FLOAT_VECTOR): the original object-space position of
  the corner's vertex. Modifiers copy it unchanged where a corner comes straight
  from an original corner (Subdivision keeps the coarse corners, Array and Mirror
  copy them, Solidify duplicates them) and interpolate it inside the face
  elsewhere, where it becomes the point's own position on the original face
  (interpolation reproduces positions: Bevel's corners, moved along the face's
  edges, read as a point at the bevel width from their vertex).

The attributes are put on the original meshes just before the export evaluates
the scene and removed right after (`tagged`): the user's meshes come back as
they were. Deforming modifiers do not matter (the tags are not positions in
the evaluated mesh).

Mapping (`corner_map`): each evaluated corner on a face tagged f belongs to the
corner of original face f whose vertex is nearest to its tag. An original corner
takes the value of one of the evaluated corners that belong to it: a copy of it
(tag = its position: Subdivision's coarse corners, Array's and Mirror's copies,
Solidify's sides), else one whose tag lies inside the face, off its edges
(Bevel's shrunk face, whose strips and corner patches are projected onto the
edges), else the nearest, the first in loop-triangle order among equals
(Cycles' rule: an Array's first copy, a Mirror's unmirrored half, Solidify's
original side); then, at that evaluated vertex, the first triangle from the
same original face (Cycles' rule again, where several faces meet). An original
corner that none belongs to (merged away by Weld, collapsed by Decimate) takes
the nearest evaluated corner of its face; one whose face is gone entirely takes
a mapped corner at the same vertex, else at the nearest vertex through the
mesh's edges. Those are counted (`CornerMap.nearest`) and reported.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ORIGIN_FACE = ".radiosity_origin_face"
ORIGIN_CORNER = ".radiosity_origin_corner"


@dataclass
class CornerMap:
    """For every corner of an original mesh, the evaluated corner whose value it takes."""
    source: np.ndarray        # (n_orig_loops,) int64 evaluated loop index
    nearest: int = 0          # original corners without a counterpart (nearest value used)

    @property
    def corners(self) -> int:
        return len(self.source)


# --------------------------------------------------------------------------- tags on the original meshes

def _buffers(mesh):
    nP, nL, nV = len(mesh.polygons), len(mesh.loops), len(mesh.vertices)
    ls = np.empty(nP, np.int32)
    mesh.polygons.foreach_get("loop_start", ls)
    tot = np.empty(nP, np.int32)
    mesh.polygons.foreach_get("loop_total", tot)
    lv = np.empty(nL, np.int32)
    mesh.loops.foreach_get("vertex_index", lv)
    co = np.empty(nV * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    return ls, tot, lv, co.reshape(nV, 3)


def _remove(mesh):
    for name in (ORIGIN_FACE, ORIGIN_CORNER):
        attr = mesh.attributes.get(name)
        if attr is not None:
            mesh.attributes.remove(attr)


def tag(mesh) -> bool:
    """Put the origin attributes on one original mesh; False if it cannot take them."""
    if getattr(mesh, "library", None) is not None or not getattr(mesh, "is_editable", True):
        return False
    if getattr(mesh, "is_editmode", False) or len(mesh.polygons) == 0:
        return False
    ls, tot, lv, co = _buffers(mesh)
    _remove(mesh)
    try:
        face = mesh.attributes.new(ORIGIN_FACE, "INT", "FACE")
        face.data.foreach_set("value", np.arange(1, len(ls) + 1, dtype=np.int32))
        corner = mesh.attributes.new(ORIGIN_CORNER, "FLOAT_VECTOR", "CORNER")
        corner.data.foreach_set("vector", co[lv].reshape(-1))
    except BaseException:
        _remove(mesh)
        raise
    mesh.update()
    return True


def untag(mesh) -> None:
    """Remove the origin attributes (the mesh is as it was before `tag`)."""
    try:
        _remove(mesh)
        mesh.update()
    except ReferenceError:          # removed meanwhile: nothing left to clean
        pass


# Modifiers that only move vertices or change data on them: a stack of these
# alone keeps the topology, and its object is written directly (no tags needed).
KEEPS_TOPOLOGY = frozenset({
    "ARMATURE", "CAST", "CURVE", "DISPLACE", "HOOK", "LAPLACIANDEFORM", "LAPLACIANSMOOTH",
    "LATTICE", "MESH_DEFORM", "SHRINKWRAP", "SIMPLE_DEFORM", "SMOOTH", "CORRECTIVE_SMOOTH",
    "SURFACE_DEFORM", "WARP", "WAVE", "MESH_CACHE", "MESH_SEQUENCE_CACHE", "NORMAL_EDIT",
    "WEIGHTED_NORMAL", "UV_PROJECT", "UV_WARP", "VERTEX_WEIGHT_EDIT", "VERTEX_WEIGHT_MIX",
    "VERTEX_WEIGHT_PROXIMITY", "DATA_TRANSFER", "VOLUME_DISPLACE",
})


def _may_change_topology(ob) -> bool:
    return any((m.show_viewport or m.show_render) and m.type not in KEEPS_TOPOLOGY
               for m in ob.modifiers)


def tag_scene(objects) -> list:
    """Tag the meshes of the mesh objects whose modifiers may change the topology;
    the meshes tagged."""
    done, out = set(), []
    for ob in objects:
        if ob.type != "MESH" or ob.data is None or not _may_change_topology(ob):
            continue
        mesh = ob.data
        key = mesh.name_full
        if key in done:
            continue
        done.add(key)
        try:
            ok = tag(mesh)
        except BaseException:
            for m in out:
                untag(m)
            raise
        if ok:
            out.append(mesh)
    return out


# --------------------------------------------------------------------------- reading the evaluated mesh

def read_tags(mesh):
    """(face tag (P,), corner tag (L,3)) of an evaluated mesh, or None if the
    modifiers dropped them (Remesh, some geometry nodes)."""
    fa, ca = mesh.attributes.get(ORIGIN_FACE), mesh.attributes.get(ORIGIN_CORNER)
    if fa is None or ca is None or fa.domain != "FACE" or ca.domain != "CORNER":
        return None
    f = np.empty(len(mesh.polygons), np.int32)
    fa.data.foreach_get("value", f)
    c = np.empty(len(mesh.loops) * 3, np.float32)
    ca.data.foreach_get("vector", c)
    return f, c.reshape(-1, 3)


def _segment_argmin(keys, starts):
    """Index of the first minimum of `keys` in each segment [starts[i], starts[i+1])."""
    mins = np.minimum.reduceat(keys, starts)
    seg = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(keys))))
    hit = np.nonzero(keys == mins[seg])[0]
    first = np.full(len(starts), -1, np.int64)
    # hits are sorted; the first hit of each segment
    s = seg[hit]
    keep = np.ones(len(hit), bool)
    keep[1:] = s[1:] != s[:-1]
    first[s[keep]] = hit[keep]
    return first, mins


def corner_map(orig_mesh, face_tag, corner_tag, eval_loop_start, eval_tri_loops, eval_loop_vert):
    """The CornerMap of one object, or None when no evaluated corner traces back.

    `eval_tri_loops`: (T,3) evaluated loop of each exported triangle corner
    (degenerate triangles already dropped): only corners that carry a value
    can give it, and the triangle order decides among equals."""
    ls, tot, lv, co = _buffers(orig_mesh)
    P, L = len(ls), len(lv)
    n_eval_loops = len(eval_loop_vert)
    if P == 0 or L == 0:
        return None
    big = np.iinfo(np.int64).max
    rank = np.full(n_eval_loops, big, np.int64)
    tri_loops = np.asarray(eval_tri_loops, np.int64).reshape(-1)
    np.minimum.at(rank, tri_loops, np.repeat(np.arange(len(tri_loops) // 3, dtype=np.int64), 3))
    eval_tot = np.diff(np.append(eval_loop_start, n_eval_loops))
    lf = np.repeat(face_tag.astype(np.int64) - 1, eval_tot)             # original face per evaluated loop
    ok = (lf >= 0) & (lf < P) & (rank < big) & np.isfinite(corner_tag).all(axis=1)
    E = np.nonzero(ok)[0]
    if len(E) == 0:
        return None
    # Every (evaluated corner, corner of its original face) pair.
    f = lf[E]
    n = tot[f].astype(np.int64)
    pair_e = np.repeat(E, n)
    starts = np.concatenate([[0], np.cumsum(n)[:-1]])
    within = np.arange(len(pair_e)) - np.repeat(starts, n)
    pair_c = ls[f].astype(np.int64).repeat(n) + within
    diff = corner_tag[pair_e] - co[lv[pair_c]]
    d = np.einsum("ij,ij->i", diff, diff)                # squared distances (float32)
    del diff
    # Each evaluated corner belongs to the corner of its face whose vertex is nearest,
    # if no farther than the face's own size (a face tag blended by a merge points nowhere).
    loop_face = np.repeat(np.arange(P), tot)
    centre = np.zeros((P, 3))
    np.add.at(centre, loop_face, co[lv])
    centre /= np.maximum(tot, 1)[:, None]
    radius = np.zeros(P)
    np.maximum.at(radius, loop_face, np.linalg.norm(co[lv] - centre[loop_face], axis=1))
    first, _ = _segment_argmin(d, starts)
    owner = pair_c[first]
    dist = np.sqrt(d[first].astype(np.float64))
    belongs = dist <= 2.0 * radius[f] + 1e-9
    scale = max(float(np.ptp(co, axis=0).max()) if len(co) else 0.0, 1e-30)
    tol = 1e-6 * scale
    source = np.full(L, -1, np.int64)
    # Per original corner, among the evaluated corners that belong to it: one
    # whose tag is the original position itself (a copied corner: Subdivision's
    # coarse corners, Array's and Mirror's copies), else one on an evaluated face
    # that keeps every corner of the original face, else one whose tag is inside
    # the face (both: Bevel's shrunk face, not its strips and patches), else the
    # nearest; the first in triangle order among equals (Cycles' rule).
    cand = np.nonzero(belongs)[0]
    copied = dist[cand] <= tol
    has_copy = np.zeros(L, bool)
    has_copy[owner[cand[copied]]] = True
    keep = copied | ~has_copy[owner[cand]]       # a copy, when there is one, is all that counts
    cand, copied = cand[keep], copied[keep]
    inside = np.zeros(len(E), bool)
    whole = np.zeros(len(cand), bool)
    rest = ~copied
    if rest.any():
        # Is the tag strictly inside its original face (off every edge)? Bevel's
        # shrunk face keeps its corners inside, its strips and corner patches
        # are projected onto the edges.
        sel = np.zeros(len(E), bool)
        sel[cand[rest]] = True
        pm = np.repeat(sel, n)
        pc, pe, pn = pair_c[pm], pair_e[pm], n.repeat(n)[pm]
        last = ls[lf[pe]].astype(np.int64) + pn - 1
        nxt = np.where(pc == last, pc - pn + 1, pc + 1)
        a, b = co[lv[pc]], co[lv[nxt]]
        ab = b - a
        t = corner_tag[pe]
        u = np.clip(np.einsum("ij,ij->i", t - a, ab)
                    / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-30), 0.0, 1.0)
        off = t - a - u[:, None] * ab
        sub_starts = np.concatenate([[0], np.cumsum(n[sel])[:-1]])
        edge = np.minimum.reduceat(np.einsum("ij,ij->i", off, off), sub_starts)
        inside[sel] = np.sqrt(edge.astype(np.float64)) > 10 * tol
        # Does the evaluated face keep every corner of its original face?
        eval_face = np.repeat(np.arange(len(eval_tot)), eval_tot)
        allb = np.nonzero(belongs)[0]
        distinct = np.unique(eval_face[E[allb]].astype(np.int64) * L + owner[allb])
        cover = np.bincount(distinct // L, minlength=len(eval_tot))
        whole = cover[eval_face[E[cand]]] >= tot[f[cand]]
    if len(cand):
        o, dd, rr, ee = owner[cand], dist[cand], rank[E[cand]], E[cand]
        near = np.where(copied, 0.0, np.round(dd / (100 * tol)))   # equal within float noise
        order = np.lexsort((rr, near, ~inside[cand], ~whole, ~copied, o))
        o, ee = o[order], ee[order]
        head = np.ones(len(o), bool)
        head[1:] = o[1:] != o[:-1]
        source[o[head]] = ee[head]
    exact = source >= 0
    if exact.any():
        _first_at_vertex(source, exact, lf, E, rank, np.asarray(eval_loop_vert, np.int64), ls, tot)
    # No counterpart: the nearest evaluated corner of the same face (any pair with that corner).
    miss_pairs = ~exact[pair_c]
    if miss_pairs.any():
        pc, pd, pr, pe = pair_c[miss_pairs], d[miss_pairs], rank[pair_e[miss_pairs]], pair_e[miss_pairs]
        order = np.lexsort((pr, pd, pc))
        pc, pe = pc[order], pe[order]
        head = np.ones(len(pc), bool)
        head[1:] = pc[1:] != pc[:-1]
        source[pc[head]] = pe[head]
    # Faces gone entirely: a mapped corner at the same vertex, else spread along edges.
    if (source < 0).any():
        _spread(source, ls, tot, lv, len(co))
    if (source < 0).any():
        source[source < 0] = source[source >= 0][0]
    return CornerMap(source, int(L - exact.sum()))


def _first_at_vertex(source, which, lf, E, rank, eval_loop_vert, ls, tot):
    """At the evaluated vertex chosen for each original corner, the first corner in
    triangle order on a face from the same original face: where several evaluated
    faces meet there (Bevel's shrunk face and corner patch), Cycles' first
    triangle wins."""
    P = len(ls)
    c = np.nonzero(which)[0]
    chosen = np.zeros(int(eval_loop_vert.max()) + 1, bool)
    chosen[eval_loop_vert[source[c]]] = True
    E = E[chosen[eval_loop_vert[E]]]                     # only corners at the chosen vertices
    key_e = eval_loop_vert[E] * P + lf[E]
    order = np.lexsort((rank[E], key_e))
    key_s, loop_s = key_e[order], E[order]
    head = np.ones(len(key_s), bool)
    head[1:] = key_s[1:] != key_s[:-1]
    key_s, loop_s = key_s[head], loop_s[head]
    face_c = np.repeat(np.arange(P), tot)[c]
    want = eval_loop_vert[source[c]] * P + face_c
    at = np.searchsorted(key_s, want)
    ok = (at < len(key_s)) & (key_s[np.minimum(at, len(key_s) - 1)] == want)
    source[c[ok]] = loop_s[at[ok]]


def _spread(source, ls, tot, lv, n_verts):
    """Fill unmapped corners from mapped corners at the same vertex, then from
    neighbouring vertices (one edge ring per round) until nothing changes."""
    nxt = np.arange(len(lv)) + 1
    nxt[ls + tot - 1] = ls
    prv = np.empty_like(nxt)
    prv[nxt] = np.arange(len(lv))
    at_vert = np.full(n_verts, -1, np.int64)
    while True:
        have = source >= 0
        at_vert[lv[have][::-1]] = source[have][::-1]     # the first mapped corner per vertex
        missing = np.nonzero(~have)[0]
        if len(missing) == 0:
            return
        here = at_vert[lv[missing]]
        if (here >= 0).any():
            source[missing[here >= 0]] = here[here >= 0]
            continue
        # No mapped corner at these vertices: borrow a neighbour's (along the face's edges).
        grow = np.maximum(at_vert[lv[nxt[missing]]], at_vert[lv[prv[missing]]])
        if not (grow >= 0).any():
            # Neighbours across other faces: vertices joined by any edge.
            a, b = lv, lv[nxt]
            fill = at_vert.copy()
            for x, y in ((a, b), (b, a)):
                m = (fill[x] < 0) & (at_vert[y] >= 0)
                fill[x[m]] = at_vert[y[m]]
            if np.array_equal(fill, at_vert):
                return
            at_vert[:] = fill
            continue
        source[missing[grow >= 0]] = grow[grow >= 0]
