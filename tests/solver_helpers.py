"""Small scene builders shared by the solver tests (no bpy)."""
import numpy as np

from interleaved_radiosity.solver.scene import SceneArrays


def quads_to_arrays(quads, reflectance=0.5, emission=0.0, two_sided=False):
    """One face per quad (4 corners, counter-clockwise seen from the front)."""
    V, T, tf = [], [], []
    for f, q in enumerate(quads):
        base = 4 * f
        V.extend(np.asarray(q, float))
        T += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
        tf += [f, f]
    F = len(quads)
    rho = np.broadcast_to(np.asarray(reflectance, float).reshape(-1, 3) if np.ndim(reflectance) else np.full((1, 3), reflectance), (F, 3)).copy()
    em = np.broadcast_to(np.asarray(emission, float).reshape(-1, 3) if np.ndim(emission) else np.full((1, 3), emission), (F, 3)).copy()
    return SceneArrays(np.array(V), np.array(T), np.array(tf), rho, em,
                       face_two_sided=np.full(F, two_sided))


def random_dense_system(rng, n):
    """A random symmetric throughput G with row sums of F = G/A below 1."""
    A = rng.uniform(0.2, 3.0, n)
    G = rng.uniform(0, 1, (n, n)) * (rng.uniform(0, 1, (n, n)) < 0.6)
    G[0, 1] = 0.5  # never all zero
    G = np.triu(G, 1)
    G = G + G.T
    F = G / A[:, None]
    F *= rng.uniform(0.3, 0.999) / F.sum(1).max()
    G = F * A[:, None]
    rho = rng.uniform(0, 0.95, (n, 3))
    E = np.where(rng.uniform(0, 1, (n, 1)) < 0.2, rng.uniform(0, 10, (n, 3)), 0.0)
    E[0] = rng.uniform(1, 10, 3)
    return A, G / A[:, None], rho, E


def grid_quads(o, u, v, n, m):
    """An n x m grid of quads spanning o + [0,1] u + [0,1] v (facing u x v)."""
    o, u, v = (np.asarray(x, float) for x in (o, u, v))
    return [[o + i / n * u + j / m * v, o + (i + 1) / n * u + j / m * v,
             o + (i + 1) / n * u + (j + 1) / m * v, o + i / n * u + (j + 1) / m * v]
            for i in range(n) for j in range(m)]


def block_quads(lo, hi, h, bottom=False):
    """A square block [lo, hi]^2 x [0, h] standing on the plane z = 0: its top and
    four sides facing out, and with `bottom` its face on the plane, facing down."""
    quads = [
        [(lo, lo, h), (hi, lo, h), (hi, hi, h), (lo, hi, h)],            # top
        [(lo, lo, 0), (hi, lo, 0), (hi, lo, h), (lo, lo, h)],            # -y side
        [(hi, lo, 0), (hi, hi, 0), (hi, hi, h), (hi, lo, h)],            # +x side
        [(hi, hi, 0), (lo, hi, 0), (lo, hi, h), (hi, hi, h)],            # +y side
        [(lo, hi, 0), (lo, lo, 0), (lo, lo, h), (lo, hi, h)],            # -x side
    ]
    if bottom:
        quads.append([(lo, lo, 0), (lo, hi, 0), (hi, hi, 0), (hi, lo, 0)])
    return quads


def lamp_under_ceiling_box(gap=0.005):
    """A closed 1 m box (ceiling in 5 cm cells, walls and floor 8 x 8), a two-sided
    black lamp 0.2 x 0.25 m facing down `gap` under the ceiling, gridded along its
    outline; reflectance 0.5 elsewhere. (validated arrays, the quads); the lamp is the last face."""
    z = 1.0 - gap
    ceiling = grid_quads((0, 0, 1), (0, 1, 0), (1, 0, 0), 20, 20)          # facing down
    walls = (grid_quads((0, 0, 0), (1, 0, 0), (0, 1, 0), 8, 8) + grid_quads((0, 1, 0), (1, 0, 0), (0, 0, 1), 8, 8)
             + grid_quads((0, 0, 0), (0, 0, 1), (1, 0, 0), 8, 8) + grid_quads((0, 0, 0), (0, 1, 0), (0, 0, 1), 8, 8)
             + grid_quads((1, 0, 0), (0, 0, 1), (0, 1, 0), 8, 8))
    lamp = [(0.4, 0.4, z), (0.4, 0.65, z), (0.6, 0.65, z), (0.6, 0.4, z)]   # faces down
    quads = ceiling + walls + [lamp]
    F = len(quads)
    arr = quads_to_arrays(quads, reflectance=[[0.5] * 3] * (F - 1) + [[0.0] * 3],
                          emission=[[0.0] * 3] * (F - 1) + [[1.0] * 3])
    arr.face_two_sided = np.arange(F) == F - 1
    return arr.validated(), quads


def mc_row_sums(el, triangles, rays, rng):
    """(n,) each element's sum of form factors to the front of every triangle in
    `triangles` (m,3,3; one-sided, facing by their winding), by cosine-weighted
    Monte Carlo from points spread over the element: the fraction of rays whose
    first hit is a triangle's front. An Embree scene of its own (embreex), so
    the oracle shares no code with the solver's visibility or form factors."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    tri = np.asarray(triangles, np.float64)
    lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
    scale = float(np.linalg.norm(hi - lo))
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray((tri - lo) / scale, np.float32))
    tn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    tris, w = el.tris, el.tri_weight
    a = 0.5 * np.linalg.norm(np.cross(tris[:, :, 1] - tris[:, :, 0], tris[:, :, 2] - tris[:, :, 0]), axis=-1) * w
    nrm = el.normal
    helper = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(nrm, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(nrm, u)
    e = np.repeat(np.arange(el.n), rays)
    T = tris[e, (rng.random(len(e)) < a[e, 1] / a[e].sum(1)).astype(int)]
    s, r2 = np.sqrt(rng.random(len(e))), rng.random(len(e))
    P = (1 - s)[:, None] * T[:, 0] + (s * (1 - r2))[:, None] * T[:, 1] + (s * r2)[:, None] * T[:, 2]
    r, phi = np.sqrt(rng.random(len(e))), 2 * np.pi * rng.random(len(e))
    D = ((r * np.cos(phi))[:, None] * u[e] + (r * np.sin(phi))[:, None] * v[e]
         + np.sqrt(1 - r * r)[:, None] * nrm[e])
    O = (P + 1e-7 * scale * nrm[e] - lo) / scale
    prim = np.asarray(scene.run(np.ascontiguousarray(O, np.float32), np.ascontiguousarray(D, np.float32),
                                query="INTERSECT"))
    hit = prim >= 0
    front = np.zeros(len(e), bool)
    front[hit] = np.einsum("kc,kc->k", D[hit], tn[prim[hit]]) < 0
    return front.reshape(el.n, rays).mean(1)


def room_with_box(cuts=1):
    """A closed 4 x 3 x 2.5 m room whose floor, ceiling and walls are cuts x cuts
    quads (1: one quad each, as imported), a 0.8 m box standing on the floor in
    one quad a face, a lamp 0.6 x 0.4 m 1 cm under the ceiling (the last face).
    (validated arrays, the box's bottom corner points)."""
    L, W, H = 4.0, 3.0, 2.5
    planes = [grid_quads((0, 0, 0), (L, 0, 0), (0, W, 0), cuts, cuts),           # floor, up
              grid_quads((0, 0, H), (0, W, 0), (L, 0, 0), cuts, cuts),           # ceiling, down
              grid_quads((0, 0, 0), (0, 0, H), (L, 0, 0), cuts, cuts),           # y = 0, facing +y
              grid_quads((0, W, 0), (L, 0, 0), (0, 0, H), cuts, cuts),           # y = W, facing -y
              grid_quads((0, 0, 0), (0, W, 0), (0, 0, H), cuts, cuts),           # x = 0, facing +x
              grid_quads((L, 0, 0), (0, 0, H), (0, W, 0), cuts, cuts)]           # x = L, facing -x
    box = [[(x + 0.6, y + 0.5, z) for x, y, z in q] for q in block_quads(0.0, 0.8, 0.8)]
    z = H - 0.01
    lamp = [(1.7, 1.3, z), (1.7, 1.7, z), (2.3, 1.7, z), (2.3, 1.3, z)]          # faces down
    quads = [q for p in planes for q in p] + box + [lamp]
    F = len(quads)
    arr = quads_to_arrays(quads, reflectance=[[0.6] * 3] * (F - 1) + [[0.0] * 3],
                          emission=[[0.0] * 3] * (F - 1) + [[10.0] * 3])
    arr.face_two_sided = np.arange(F) == F - 1
    bottom = np.array([(0.6, 0.5, 0), (1.4, 0.5, 0), (1.4, 1.3, 0), (0.6, 1.3, 0)])
    return arr.validated(), bottom


def overlapping_room(cuts=12, overlap=0.005):
    """A 2 x 1.5 x 1.25 m room of six separate gridded planes (cuts x cuts each)
    that run `overlap` past each other at the edges, as imported rooms do, all
    two-sided; a two-sided lamp 0.5 x 0.3 m 1 cm under the ceiling (the last
    face). Each plane's rim strip lies behind the plane it overlaps: Cycles has
    it black. (validated arrays, the interior box (lo, hi))."""
    L, W, H, o = 2.0, 1.5, 1.25, overlap
    planes = [grid_quads((-o, -o, 0), (L + 2 * o, 0, 0), (0, W + 2 * o, 0), cuts, cuts),        # floor, up
              grid_quads((-o, -o, H), (0, W + 2 * o, 0), (L + 2 * o, 0, 0), cuts, cuts),        # ceiling, down
              grid_quads((-o, 0, -o), (L + 2 * o, 0, 0), (0, 0, H + 2 * o), cuts, cuts),        # y = 0, facing +y
              grid_quads((-o, W, -o), (0, 0, H + 2 * o), (L + 2 * o, 0, 0), cuts, cuts),        # y = W, facing -y
              grid_quads((0, -o, -o), (0, 0, H + 2 * o), (0, W + 2 * o, 0), cuts, cuts),        # x = 0, facing +x
              grid_quads((L, -o, -o), (0, W + 2 * o, 0), (0, 0, H + 2 * o), cuts, cuts)]        # x = L, facing -x
    z = H - 0.01
    lamp = [(L / 2 - 0.25, W / 2 - 0.15, z), (L / 2 - 0.25, W / 2 + 0.15, z),
            (L / 2 + 0.25, W / 2 + 0.15, z), (L / 2 + 0.25, W / 2 - 0.15, z)]        # faces down
    quads = [q for p in planes for q in p] + [lamp]
    F = len(quads)
    arr = quads_to_arrays(quads, reflectance=[[0.6] * 3] * (F - 1) + [[0.0] * 3],
                          emission=[[0.0] * 3] * (F - 1) + [[5.0] * 3], two_sided=True)
    return arr.validated(), (np.zeros(3), np.array([L, W, H]))


def lamp_rooms(n_rooms=3, cuts=4):
    """n_rooms closed 4 x 3 x 2.5 m rooms in a row along x, 10 cm apart, their
    faces cuts x cuts quads, each with four 40 cm lamps of 2 x 2 quads, two-sided,
    1 cm under its ceiling (n_rooms x 32 emitter elements). Validated arrays."""
    L, W, H, gap = 4.0, 3.0, 2.5, 0.1
    quads, em = [], []
    for r in range(n_rooms):
        x0 = r * (L + gap)
        planes = [grid_quads((x0, 0, 0), (L, 0, 0), (0, W, 0), cuts, cuts),         # floor, up
                  grid_quads((x0, 0, H), (0, W, 0), (L, 0, 0), cuts, cuts),         # ceiling, down
                  grid_quads((x0, 0, 0), (0, 0, H), (L, 0, 0), cuts, cuts),
                  grid_quads((x0, W, 0), (L, 0, 0), (0, 0, H), cuts, cuts),
                  grid_quads((x0, 0, 0), (0, W, 0), (0, 0, H), cuts, cuts),
                  grid_quads((x0 + L, 0, 0), (0, 0, H), (0, W, 0), cuts, cuts)]
        for p in planes:
            quads += p
            em += [False] * len(p)
        for cx in (x0 + 1.0, x0 + 3.0):
            for cy in (1.0, 2.0):
                lq = grid_quads((cx - 0.2, cy - 0.2, H - 0.01), (0, 0.4, 0), (0.4, 0, 0), 2, 2)   # facing down
                quads += lq
                em += [True] * len(lq)
    em = np.array(em)
    F = len(quads)
    arr = quads_to_arrays(quads, reflectance=np.where(em[:, None], 0.0, 0.6) * np.ones((F, 3)),
                          emission=np.where(em[:, None], 10.0, 0.0) * np.ones((F, 3)))
    arr.face_two_sided = em.copy()
    return arr.validated()
