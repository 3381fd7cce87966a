"""A lamp just under a one-quad ceiling must not leak its trapped light into the room
(solver/geometry/emitter_split.py). Oracle: the same room with the ceiling cut along
the lamp's outline (then no element straddles the gap's edge)."""
import numpy as np

from interleaved_radiosity.solver import SolveOptions, solve
from interleaved_radiosity.solver.geometry.emitter_split import emitter_split

from solver_helpers import quads_to_arrays

W, D, H = 4.0, 3.0, 2.5          # room
LX, LY, GAP = (1.5, 2.5), (1.0, 2.0), 0.01


def room(ceiling_cut):
    floor = [(0, 0, 0), (W, 0, 0), (W, D, 0), (0, D, 0)]
    walls = [[(0, 0, 0), (0, 0, H), (W, 0, H), (W, 0, 0)], [(W, 0, 0), (W, 0, H), (W, D, H), (W, D, 0)],
             [(W, D, 0), (W, D, H), (0, D, H), (0, D, 0)], [(0, D, 0), (0, D, H), (0, 0, H), (0, 0, 0)]]
    xs, ys = (0, LX[0], LX[1], W), (0, LY[0], LY[1], D)
    if ceiling_cut:
        ceiling = [[(x0, y0, H), (x0, y1, H), (x1, y1, H), (x1, y0, H)]
                   for x0, x1 in zip(xs[:-1], xs[1:]) for y0, y1 in zip(ys[:-1], ys[1:])]
    else:
        ceiling = [[(0, 0, H), (0, D, H), (W, D, H), (W, 0, H)]]
    z = H - GAP
    lamp = [[(LX[0], LY[0], z), (LX[0], LY[1], z), (LX[1], LY[1], z), (LX[1], LY[0], z)],   # facing down
            [(LX[0], LY[0], z), (LX[1], LY[0], z), (LX[1], LY[1], z), (LX[0], LY[1], z)]]   # facing up (two-sided)
    quads = [floor] + walls + ceiling + lamp
    n = len(quads)
    rho = [[0.6] * 3] * (n - 2) + [[0.0] * 3] * 2
    em = [[0.0] * 3] * (n - 2) + [[5.0] * 3] * 2
    return quads_to_arrays(quads, reflectance=rho, emission=em), 1 + len(walls) + len(ceiling)


def floor_and_walls(res, n_fw):
    el = res.elements
    m = el.face < 5                                   # floor and walls
    return (res.radiosity[m] * el.area[m, None]).sum(0) / el.area[m].sum()


def test_one_quad_ceiling_does_not_leak():
    cut, _ = room(True)
    one, _ = room(False)
    opts = dict(method="exact", coarse_divisions=0)  # faces as they are: one quad a wall
    ref = floor_and_walls(solve(cut, SolveOptions(**opts, split_near_emitters=False)), 5)
    leaky = floor_and_walls(solve(one, SolveOptions(**opts, split_near_emitters=False)), 5)
    fixed = floor_and_walls(solve(one, SolveOptions(**opts)), 5)
    assert (leaky / ref - 1).min() > 0.3             # the leak is real without the split (measured +48%)
    # measured +4.0%: elements a quarter of the lamp still straddle its outline
    np.testing.assert_allclose(fixed, ref, rtol=0.05)


def test_only_faces_the_lamp_outline_crosses_are_split():
    one, _ = room(False)
    k = emitter_split(one.validated())
    assert k is not None
    tri_face = one.tri_face
    assert (k[tri_face < 5] == 1).all()              # floor and walls: no lamp close in front
    assert (k[tri_face == 5] > 1).all()              # the ceiling's two triangles
    cut, _ = room(True)
    k = emitter_split(cut.validated())
    assert k is None                                 # cut along the outline: nothing straddles it


def test_the_grid_finds_every_pair_within_reach():
    """emitter_split looks only at (receiver, lamp) pairs from a grid of cells:
    none within a lamp's reach may be missed (every pair was tested before)."""
    from interleaved_radiosity.solver.geometry.emitter_split import CLOSE, near_pairs
    rng = np.random.default_rng(5)
    c_r, c_s = rng.uniform(0, 10, (3000, 3)), rng.uniform(0, 10, (200, 3))
    e_r, d_s = rng.uniform(0.05, 0.5, 3000), rng.uniform(0.05, 0.8, 200)
    r, j = near_pairs(c_r, e_r, c_s, d_s)
    got = set(zip(r.tolist(), j.tolist()))
    assert len(got) == len(r)                       # no pair twice
    dist = np.linalg.norm(c_r[:, None] - c_s[None], axis=2)
    want = np.argwhere(dist < (1 + CLOSE) * d_s[None] + e_r[:, None])
    assert len(want) > 50
    assert set(map(tuple, want.tolist())) <= got
    assert len(got) < 0.2 * len(c_r) * len(c_s)      # and far fewer than all


def test_a_lamp_far_from_every_receiver_splits_nothing():
    """All receivers beyond every lamp's reach (the first filter leaves none): no
    split, and no error (the grid's reach of no receivers raised)."""
    floor = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
    lamp = [(50, 50, 5), (50, 51, 5), (51, 51, 5), (51, 50, 5)]
    arr = quads_to_arrays([floor, lamp], emission=np.array([[0.0] * 3, [5.0] * 3])).validated()
    assert emitter_split(arr) is None


def test_blocks_of_receivers_and_lamps_give_the_same_splits(monkeypatch):
    """The grid search and the inside test run in blocks to bound memory
    (RECEIVER_BLOCK, LAMP_BLOCK); blocks of a few give the splits of one block."""
    from interleaved_radiosity.solver.geometry import emitter_split as es
    one, _ = room(False)
    whole = es.emitter_split(one.validated())
    monkeypatch.setattr(es, "RECEIVER_BLOCK", 3)
    monkeypatch.setattr(es, "LAMP_BLOCK", 2)
    np.testing.assert_array_equal(es.emitter_split(one.validated()), whole)
    c_r = np.random.default_rng(1).uniform(0, 10, (500, 3))
    c_s = np.random.default_rng(2).uniform(0, 10, (40, 3))
    r1, j1 = es.near_pairs(c_r, np.full(500, 0.3), c_s, np.full(40, 0.5))
    monkeypatch.setattr(es, "RECEIVER_BLOCK", 1 << 14)
    r2, j2 = es.near_pairs(c_r, np.full(500, 0.3), c_s, np.full(40, 0.5))
    assert set(zip(r1.tolist(), j1.tolist())) == set(zip(r2.tolist(), j2.tolist())) and len(r1) > 10


def test_the_inside_test_agrees_with_barycentric_coordinates():
    """_covered's edge signs (no projection onto the receiver's plane) against
    barycentric coordinates of the points projected along the receiver's
    normal, on random tilted receivers and lamps (points near an edge, where
    rounding may decide, left out)."""
    from interleaved_radiosity.solver.geometry.emitter_split import _covered
    rng = np.random.default_rng(3)
    R, P, L = 40, 30, 200
    n = rng.normal(size=(R, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    pts = rng.uniform(-1, 1, (R, P, 3))
    owner = rng.integers(0, R, L)
    lamps = rng.uniform(-1, 1, (L, 3, 3)) + 0.3 * n[owner][:, None, :]
    want = np.zeros((R, P), bool)
    near_edge = np.zeros((R, P), bool)
    for l in range(L):
        r = owner[l]
        e1, e2 = np.linalg.svd(np.eye(3) - np.outer(n[r], n[r]))[0][:, :2].T   # a basis of the plane
        to2 = lambda v: np.stack([v @ e1, v @ e2], -1)
        a, b, c = to2(lamps[l])
        x = to2(pts[r])
        T = np.array([b - a, c - a]).T
        uv = np.linalg.solve(T, (x - a).T).T
        bary = np.stack([1 - uv.sum(1), uv[:, 0], uv[:, 1]], 1)
        want[r] |= (bary >= 0).all(1)
        near_edge[r] |= (np.abs(bary) < 1e-6).any(1)
    got = _covered(pts, n, lamps, owner)
    assert want.sum() > 50 and (~want).sum() > 50
    np.testing.assert_array_equal(got[~near_edge], want[~near_edge])


def _gridded_ceiling_box(gap, n=30):
    """A 1 m closed box, its ceiling in n x n cells, a lamp 0.25 x 0.2 m `gap` under it,
    its outline off the grid (a quarter cell in x)."""
    from solver_helpers import grid_quads
    z = 1.0 - gap
    ceiling = grid_quads((0, 0, 1), (0, 1, 0), (1, 0, 0), n, n)
    walls = (grid_quads((0, 0, 0), (1, 0, 0), (0, 1, 0), 4, 4) + grid_quads((0, 1, 0), (1, 0, 0), (0, 0, 1), 4, 4)
             + grid_quads((0, 0, 0), (0, 0, 1), (1, 0, 0), 4, 4) + grid_quads((0, 0, 0), (0, 1, 0), (0, 0, 1), 4, 4)
             + grid_quads((1, 0, 0), (0, 0, 1), (0, 1, 0), 4, 4))
    lamp = [(0.375, 0.4, z), (0.375, 0.6, z), (0.625, 0.6, z), (0.625, 0.4, z)]
    quads = ceiling + walls + [lamp]
    F = len(quads)
    arr = quads_to_arrays(quads, reflectance=[[0.7] * 3] * (F - 1) + [[0.0] * 3],
                          emission=[[0.0] * 3] * (F - 1) + [[1.0] * 3])
    arr.face_two_sided = np.arange(F) == F - 1
    return arr.validated(), n * n


def test_cells_along_a_narrow_gaps_rim_are_a_few_gap_heights_across():
    """3.3 cm ceiling cells over a lamp 5 mm under them: a quarter of the lamp's size
    (8 cm) split none of them, and each cell the rim crosses held one mean of the
    bright strip over the lamp and the dim one beside it (the user box 1-1.7% too
    bright against Cycles). Now the cells the outline crosses are split to at most
    GAP_CELLS gap heights; cells wholly over or beside the lamp stay whole."""
    from interleaved_radiosity.solver.geometry import emitter_split as ES
    arr, n_ceiling = _gridded_ceiling_box(0.005)
    k = emitter_split(arr)
    assert k is not None
    split = np.flatnonzero(k > 1)
    assert len(split) and np.all(arr.tri_face[split] < n_ceiling)           # ceiling cells only
    longest = np.max(np.linalg.norm(arr.vertices[arr.triangles][split][:, [1, 2, 0]]
                                    - arr.vertices[arr.triangles][split], axis=2), axis=1)
    assert np.all(longest / k[split] <= ES.GAP_CELLS * 0.005 * (1 + 1e-9))
    assert len(split) < 0.1 * n_ceiling * 2                                  # the rim's cells, not the ceiling
    # a lamp hanging 5 cm under the same cells: 6 x 5 cm = 30 cm, no split
    assert emitter_split(_gridded_ceiling_box(0.05)[0]) is None


def test_the_gap_rule_keeps_to_its_share_of_the_scene(monkeypatch):
    from interleaved_radiosity.solver.geometry import emitter_split as ES
    arr, _ = _gridded_ceiling_box(0.0005)          # 0.5 mm: 2 mm elements would be 17 x 17 a cell
    monkeypatch.setattr(ES, "GAP_MIN", 0)
    k = emitter_split(arr)
    extra = int((k.astype(np.int64) ** 2 - 1).sum())
    assert 0 < extra <= ES.GAP_SHARE * len(arr.triangles)
