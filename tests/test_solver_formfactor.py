"""Form factors against analytic values, reciprocity and closed-room row sums."""
import numpy as np
import pytest

from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.geometry.visibility import Visibility
from interleaved_radiosity.solver.scenes import closed_box, cornell_box, to_arrays
from interleaved_radiosity.solver.transport.analytic import point_triangles_factor, subtriangle_points
from interleaved_radiosity.solver.transport import kernels
from interleaved_radiosity.solver.transport.formfactor import FormFactors
from interleaved_radiosity.solver.warm_up import warm_up

from solver_helpers import block_quads, lamp_under_ceiling_box, mc_row_sums, quads_to_arrays

UNIT_DOWN = [(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)]   # faces -z
FLOOR = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]       # faces +z
WALL = [(0, 0, 0), (0, 0, 1), (1, 0, 1), (1, 0, 0)]        # y = 0, faces +y


@pytest.fixture(params=["numba", "numpy"])
def backend(request, monkeypatch):
    """Both pair backends face the same oracles (numba compiled kernels, numpy fallback)."""
    if request.param == "numba":
        assert kernels.AVAILABLE, f"numba did not import ({kernels.WHY_NOT}): make venv installs it"
    monkeypatch.setattr(kernels, "AVAILABLE", request.param == "numba")
    return request.param


def _ff(quads, max_size=np.inf):
    arr = quads_to_arrays(quads).validated()
    el = build_elements(arr, max_size)
    vis = Visibility(arr.vertices[arr.triangles])
    ff = FormFactors(el, vis, cache_memory_mb=0)
    return el, ff.dense()


@pytest.mark.parametrize("max_size", [np.inf, 0.5, 0.26])
def test_parallel_unit_squares(max_size, backend):
    el, G = _ff([FLOOR, UNIT_DOWN], max_size)
    F = G[el.face == 0][:, el.face == 1].sum() / el.area[el.face == 0].sum()
    assert F == pytest.approx(0.19982, rel=0.01)


@pytest.mark.parametrize("max_size", [np.inf, 0.5, 0.26])
def test_perpendicular_squares_sharing_an_edge(max_size, backend):
    el, G = _ff([FLOOR, WALL], max_size)
    F = G[el.face == 0][:, el.face == 1].sum() / el.area[el.face == 0].sum()
    assert F == pytest.approx(0.20004, rel=0.01)


def test_squares_facing_away_see_nothing():
    up = [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]  # faces +z, away from the floor's back
    down = [(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)]  # faces -z
    _, G = _ff([down, up])
    assert np.all(G == 0)


def test_occluder_blocks_the_view(backend):
    blocker = [(-1, -1, 0.5), (2, -1, 0.5), (2, 2, 0.5), (-1, 2, 0.5)]  # faces +z, between
    arr = quads_to_arrays([FLOOR, UNIT_DOWN, blocker]).validated()
    arr.face_receiver = np.array([True, True, False])
    el = build_elements(arr)
    ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), 0)
    assert el.n == 2
    assert np.all(ff.dense() == 0)


@pytest.fixture(scope="module", params=["numba", "numpy"])
def closed_room(request):
    arr = to_arrays(closed_box(cells=5), two_sided_emitters=False).validated()
    el = build_elements(arr)
    saved = kernels.AVAILABLE
    kernels.AVAILABLE = request.param == "numba" and saved
    try:
        ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=0)
        ff.dense()     # near field computed under this backend
    finally:
        kernels.AVAILABLE = saved
    ff._dense = None   # rows below are computed afresh (ff.jit keeps the backend)
    return el, ff


def test_closed_room_rows_sum_to_one(closed_room):
    el, ff = closed_room
    F = ff.dense() / el.area[:, None]
    assert np.all(np.abs(F.sum(1) - 1) < 2e-4)


def test_reciprocity_between_rows_computed_separately(closed_room):
    el, ff = closed_room
    rng = np.random.default_rng(1)
    for i, j in rng.integers(0, el.n, (20, 2)):
        gi, gj = ff.row(int(i)), ff.row(int(j))  # no cache: each row computed afresh
        assert gi[j] == pytest.approx(gj[i], rel=1e-12, abs=1e-15)


def test_row_cache_respects_its_budget():
    arr = to_arrays(closed_box(cells=3), two_sided_emitters=False).validated()
    el = build_elements(arr)
    budget_rows = 10
    ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=budget_rows * 4 * el.n / 2**20)
    for i in range(el.n):
        ff.row(i)
    assert len(ff.cache) == budget_rows
    before = ff.rows_computed
    ff.row(el.n - 1)
    assert ff.rows_computed == before  # served from the cache


def test_compiled_and_numpy_pairs_agree():
    """Every tier (near, mid, far, emitter pairs, occluders) in both backends."""
    assert kernels.AVAILABLE, f"numba did not import ({kernels.WHY_NOT}): make venv installs it"
    arr = to_arrays(cornell_box(cell_size=0.07)).validated()
    el = build_elements(arr)
    vis = Visibility(arr.vertices[arr.triangles])
    out = {}
    for use in (True, False):
        saved = kernels.AVAILABLE
        kernels.AVAILABLE = use
        try:
            ff = FormFactors(el, vis, cache_memory_mb=0)
            out[use] = ff.dense()
        finally:
            kernels.AVAILABLE = saved
        assert min(ff.pairs.values()) > 100, ff.pairs   # every tier exercised
    a, b = out[True], out[False]
    assert np.abs(a - b).max() <= 1e-5 * np.abs(b).max()
    assert np.allclose(a.sum(1) / el.area, b.sum(1) / el.area, rtol=0, atol=1e-5)
    assert np.array_equal(a, a.T)


def test_row_sums_from_the_mirror_pass_match_the_matrix():
    arr = to_arrays(closed_box(cells=6), two_sided_emitters=False).validated()
    el = build_elements(arr)
    ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=0)
    G = ff._compute_dense()
    assert ff.G_row_sums is not None      # numba path: the mirror pass sums the rows
    assert np.allclose(ff.G_row_sums, G.sum(1, dtype=np.float64), rtol=1e-12, atol=0)


def test_warm_up_runs_every_kernel_the_matrix_needs():
    """After warm_up, every compiled kernel the matrix and its rows use has a signature."""
    assert kernels.AVAILABLE, f"numba did not import ({kernels.WHY_NOT}): make venv installs it"
    warm_up()
    names = ["classify_pairs", "apply_visibility", "mirror_tiles", "near_points", "level_sum"]
    missing = [k for k in names if not getattr(kernels, k).signatures]
    assert not missing, missing
    # blocks of the whole matrix write into strided views of it: that layout too
    layouts = {sig[7].layout for sig in kernels.classify_pairs.signatures}
    assert {"C", "A"} <= layouts, layouts


def _block(x0, x1, y0, y1, h):
    """The 5 faces (no bottom) of a box standing on z = 0, counter-clockwise seen from outside."""
    return [[(x0, y0, h), (x1, y0, h), (x1, y1, h), (x0, y1, h)],
            [(x0, y0, 0), (x1, y0, 0), (x1, y0, h), (x0, y0, h)],
            [(x1, y0, 0), (x1, y1, 0), (x1, y1, h), (x1, y0, h)],
            [(x1, y1, 0), (x0, y1, 0), (x0, y1, h), (x1, y1, h)],
            [(x0, y1, 0), (x0, y0, 0), (x0, y0, h), (x0, y1, h)]]


def test_lamp_straddling_a_block_face(backend):
    """A lamp above a block, cut by the plane of the block's -x face: the face sees the
    lamp's part in front of it, unoccluded. Its emitter pairs' sigma rays to the lamp's
    points behind that plane ran through the block; they used to count as blocked
    (the user box's block faces lost 4% of the lamp, issue 11)."""
    lamp = [(-0.2, -0.1, 1.5), (-0.2, 0.1, 1.5), (0.2, 0.1, 1.5), (0.2, -0.1, 1.5)]     # faces -z
    sides = _block(0.05, 0.35, -0.15, 0.15, 0.5)
    ys, zs = np.linspace(-0.15, 0.15, 4), np.linspace(0, 0.5, 6)
    cells = [[(0.05, ys[j + 1], zs[k]), (0.05, ys[j], zs[k]), (0.05, ys[j], zs[k + 1]), (0.05, ys[j + 1], zs[k + 1])]
             for j in range(3) for k in range(5)]     # the -x face x = 0.05 in 3 x 5 cells: the lamp straddles its plane
    quads = sides[:4] + cells + [lamp]
    F = len(quads)
    arr = quads_to_arrays(quads, reflectance=[[0.5] * 3] * (F - 1) + [[0.0] * 3],
                          emission=[[0.0] * 3] * (F - 1) + [[1.0] * 3]).validated()
    el = build_elements(arr)
    G = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=0).dense()
    face = np.flatnonzero((el.face >= 4) & (el.face < F - 1))
    src = np.flatnonzero(el.face == F - 1)
    assert len(face) == 15 and len(src) == 1
    ratio = np.linalg.norm(el.centroid[face] - el.centroid[src], axis=1) / (el.diameter[face] + el.diameter[src])
    assert ((ratio > 1.5) & (ratio < 3)).all()          # the P16 tier, with 4 sigma rays for the emitter
    want = 0.0                                          # exact: level-8 contour quadrature on each face element
    for i in face:
        q, w = subtriangle_points(el.tris[i], 8)
        q, w = q.reshape(-1, 3), (w * el.tri_weight[i][:, None]).reshape(-1)
        for t in el.tris[src[0]][el.tri_weight[src[0]] > 0]:
            want += (w * point_triangles_factor(q, np.broadcast_to(el.normal[i], q.shape),
                                                np.broadcast_to(t, (len(q), 3, 3)))).sum()
    got = G[face][:, src].sum()
    assert got == pytest.approx(want, rel=0.02)


def _grid(o, u, v, n, m):
    o, u, v = (np.asarray(x, float) for x in (o, u, v))
    return [[o + i / n * u + j / m * v, o + (i + 1) / n * u + j / m * v,
             o + (i + 1) / n * u + (j + 1) / m * v, o + i / n * u + (j + 1) / m * v]
            for i in range(n) for j in range(m)]


def _parallel_rectangles(a, b, c):
    """Catalogue (Howell C-11): two directly opposed a x b rectangles c apart."""
    X, Y = a / c, b / c
    return 2 / (np.pi * X * Y) * (0.5 * np.log((1 + X * X) * (1 + Y * Y) / (1 + X * X + Y * Y))
                                  + X * np.sqrt(1 + Y * Y) * np.arctan(X / np.sqrt(1 + Y * Y))
                                  + Y * np.sqrt(1 + X * X) * np.arctan(Y / np.sqrt(1 + X * X))
                                  - X * np.arctan(X) - Y * np.arctan(Y))


def test_light_leaves_the_gap_over_a_lamp(backend):
    """A two-sided lamp 5 mm under the ceiling of a closed box, the ceiling gridded
    along its outline: the ceiling above it sees the lamp's back with the catalogue's
    factor and the rest of the room (through the slit) with 1 minus that. One
    centre ray per pair was blocked by the lamp for each of those elements, so the
    light they reflect never left the gap (0 instead of 4.4%; issue 11's user box
    3-5% too dark in its indirect light)."""
    arr, quads = lamp_under_ceiling_box(0.005)
    F = len(quads)
    el = build_elements(arr)
    G = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=0).dense()
    lamp_el = np.flatnonzero(el.face == F - 1)
    back = lamp_el[el.normal[lamp_el, 2] > 0]
    c = el.centroid
    patch = np.flatnonzero((el.face < 400) & (c[:, 0] > 0.4) & (c[:, 0] < 0.6) & (c[:, 1] > 0.4) & (c[:, 1] < 0.65))
    assert len(back) == 1 and len(patch) == 20
    A = el.area[patch].sum()
    to_back = G[patch][:, back].sum() / A
    to_room = (G[patch].sum() - G[patch][:, back].sum()) / A
    want = _parallel_rectangles(0.2, 0.25, 0.005)
    assert to_back == pytest.approx(want, abs=0.01)
    assert to_room == pytest.approx(1 - want, rel=0.1), (to_room, 1 - want)


def test_row_sums_of_one_quad_faces_next_to_a_box_match_monte_carlo(backend):
    """A closed room of one quad per wall with a box of five one-quad faces on
    its floor (the shape of an imported OBJ): every element's row sum against
    cosine-weighted rays that count first hits on the front of a face. A near
    pair's rays once went to the receiver's points evenly, also to points behind
    the source (the floor under and behind a box face: a ray back through the
    box) and to far parts of a large receiver as often as to the part next to
    the source: the box's faces summed to 0.71-0.84 of a closed room's 1, the
    floor to 0.75."""
    X, Y, Z = 4.0, 3.0, 2.5
    room = [[(0, 0, 0), (X, 0, 0), (X, Y, 0), (0, Y, 0)],          # floor, up
            [(0, 0, Z), (0, Y, Z), (X, Y, Z), (X, 0, Z)],          # ceiling, down
            [(0, 0, 0), (0, 0, Z), (X, 0, Z), (X, 0, 0)],          # y = 0, facing +y
            [(0, Y, 0), (X, Y, 0), (X, Y, Z), (0, Y, Z)],          # y = Y, facing -y
            [(0, 0, 0), (0, Y, 0), (0, Y, Z), (0, 0, Z)],          # x = 0, facing +x
            [(X, 0, 0), (X, 0, Z), (X, Y, Z), (X, Y, 0)]]          # x = X, facing -x
    box = [[(x + 0.6, y + 0.5, z) for x, y, z in q] for q in block_quads(0.0, 0.8, 0.8)]
    quads = room + box
    arr = quads_to_arrays(quads).validated()
    el = build_elements(arr, np.inf)
    G = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=0).dense()
    ours = G.sum(1, dtype=np.float64) / el.area
    mc = mc_row_sums(el, arr.vertices[arr.triangles], 8192, np.random.default_rng(7))
    on_box = el.face >= len(room)
    assert on_box.sum() == 5
    # 8,192 rays: one standard deviation at most 0.0055 per element
    assert np.all(np.abs(ours[on_box] - mc[on_box]) < 0.03), (ours[on_box], mc[on_box])
    assert np.all(np.abs(ours[~on_box] - mc[~on_box]) < 0.03), (ours[~on_box], mc[~on_box])


def test_blocked_near_pairs_skip_the_richardson_partner_and_keep_their_values(monkeypatch):
    """Near pairs whose every ray is blocked (a plate between two parallel
    squares) get 0 whatever their unoccluded value is, so the compiled path
    asks the level-2L partner (kernels.level_sum) only of the pairs with a
    free ray; the values are those of the partner asked of every pair."""
    assert kernels.AVAILABLE, f"numba did not import ({kernels.WHY_NOT}): make venv installs it"
    from interleaved_radiosity.solver.transport import nearfield

    plate = [(-0.5, -0.5, 0.5), (1.5, -0.5, 0.5), (1.5, 1.5, 0.5), (-0.5, 1.5, 0.5)]
    shift = lambda q: [(x + 5, y, z) for x, y, z in q]
    arr = quads_to_arrays([FLOOR, UNIT_DOWN, plate, shift(FLOOR), shift(UNIT_DOWN)]).validated()
    el = build_elements(arr, 0.34)
    ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=0)
    pairs = lambda f0, f1: np.array([(i, j) for i in np.flatnonzero(el.face == f0) for j in np.flatnonzero(el.face == f1)])
    blocked, seen = pairs(0, 1), pairs(3, 4)
    ab = np.concatenate([blocked, seen])
    a, b = ab.min(1), ab.max(1)
    rows = []
    level_sum = kernels.level_sum

    def spy(*args):
        rows.append(len(args[-1]))
        return level_sum(*args)
    monkeypatch.setattr(kernels, "level_sum", spy)
    g = ff._near(a, b)
    assert sum(rows) == len(seen)          # the partner for the pairs with a free ray only
    monkeypatch.setattr(nearfield, "PARTNER_ALL", True)
    rows.clear()
    g_all = ff._near(a, b)
    assert sum(rows) == len(a)
    assert np.array_equal(g, g_all)
    assert np.all(g[:len(blocked)] == 0) and np.all(g[len(blocked):] > 0)
