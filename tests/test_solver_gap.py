"""The slit around a lamp hung just under a ceiling (solver/transport/gap.py),
against the catalogue's factor between directly opposed rectangles."""
import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions, Solver
from interleaved_radiosity.solver.transport.gap import find_cavities

from solver_helpers import quads_to_arrays
from test_solver_formfactor import _grid, _parallel_rectangles

GAP = 0.01 / 3          # the furnished floor's lamps scaled to a 1 m box: 0.6 m lamps 1 cm under the ceiling


def lamp_box(two_sided=True):
    """A closed 1 m box, its ceiling in 0.1 m cells, a lamp of 2 x 2 quads 0.2 m
    across hung GAP under it (the cells over it are 30 times the gap across: no
    ray from them to the room passes the slit)."""
    z = 1.0 - GAP
    ceiling = _grid((0, 0, 1), (0, 1, 0), (1, 0, 0), 10, 10)        # facing down
    walls = (_grid((0, 0, 0), (1, 0, 0), (0, 1, 0), 6, 6) + _grid((0, 1, 0), (1, 0, 0), (0, 0, 1), 6, 6)
             + _grid((0, 0, 0), (0, 0, 1), (1, 0, 0), 6, 6) + _grid((0, 0, 0), (0, 1, 0), (0, 0, 1), 6, 6)
             + _grid((1, 0, 0), (0, 0, 1), (0, 1, 0), 6, 6))
    lamp = _grid((0.4, 0.4, z), (0, 0.2, 0), (0.2, 0, 0), 2, 2)      # facing down
    quads = ceiling + walls + lamp
    F, L = len(quads), len(lamp)
    arr = quads_to_arrays(quads, reflectance=[[0.5] * 3] * (F - L) + [[0.0] * 3] * L,
                          emission=[[0.0] * 3] * (F - L) + [[1.0] * 3] * L)
    arr.face_two_sided = np.arange(F) >= F - L if two_sided else np.zeros(F, bool)
    return arr.validated(), F - L


def shares(open_slits):
    arr, first_lamp = lamp_box()
    s = Solver(arr, SolveOptions(storage="matrix", method="gathering", corner_gather=False, open_slits=open_slits))
    el, G = s.elements, s.rows.G.astype(np.float64)
    lamp = el.face >= first_lamp
    back = np.flatnonzero(lamp & (el.normal[:, 2] > 0))
    c = el.centroid
    over = np.flatnonzero(~lamp & (el.normal[:, 2] < 0) & (np.abs(c[:, 2] - 1) < 1e-9)
                          & (np.abs(c[:, 0] - 0.5) < 0.1) & (np.abs(c[:, 1] - 0.5) < 0.1))
    assert len(back) == 4 and len(over) == 4
    cav = np.concatenate([back, over])
    out = {}
    for name, rows, cover in (("ceiling", over, back), ("back", back, over)):
        A = el.area[rows].sum()
        g = G[rows]
        out[name] = (g.sum() - g[:, cover].sum()) / A           # through the slit: everything but the cover
    return out, s, G, cav


def test_the_slit_lets_out_what_the_catalogue_leaves():
    """The ceiling over the lamp and the lamp's back each see the other with the
    catalogue's F; 1 - F of their hemisphere is the slit. Without the slit term
    the ceiling's share was 0 (every ray met the lamp) and the near field's F
    0.974 (its uniform points miss the centimetre at the rim where the point
    factor falls); with it, F within 0.1% and the ceiling's share within 3% of
    1 - F."""
    want = 1 - _parallel_rectangles(0.2, 0.2, GAP)
    before, *_ = shares(False)
    after, s, G, cav = shares(True)
    assert before["ceiling"] < 0.2 * want, (before, want)
    assert after["ceiling"] == pytest.approx(want, rel=0.03), (after, want)
    # the lamp's back: no slit term (its rays found 45% of its slit, gap.FAILED),
    # but its pairs with the ceiling just beyond the rim, now from the graded
    # rule, unoccluded, are the rest of it (within 5%: part of it is still rays)
    assert after["back"] == pytest.approx(want, rel=0.05), (after, want)
    el = s.elements
    back, over = cav[:4], cav[4:]
    f = G[back][:, over].sum() / el.area[back].sum()
    assert f == pytest.approx(1 - want, rel=1e-3)
    assert after["back"] > before["back"]
    np.testing.assert_allclose(G, G.T, rtol=1e-6, atol=1e-9)          # reciprocity kept
    sums = G[cav[4:]].sum(1) / s.elements.area[cav[4:]]
    assert np.abs(sums - 1).max() < 1e-3, sums                       # the ceiling cells' rows are whole again
    assert s.slits["elements"] == 4 and s.slits["share"] > 0


def test_faces_beside_the_lamp_get_nothing_and_lampless_scenes_no_cavities():
    """Only faces over the lamp's outline are cavities (those beside it see the
    room already); a scene without emitters close in front of a face has none."""
    arr, first_lamp = lamp_box()
    s = Solver(arr, SolveOptions(storage="matrix", method="gathering", corner_gather=False))
    assert s.slits["elements"] == 4                 # the 4 ceiling cells over the lamp
    far = quads_to_arrays(_grid((0, 0, 1), (0, 1, 0), (1, 0, 0), 4, 4) + _grid((0.4, 0.4, 0.5), (0, 0.2, 0), (0.2, 0, 0), 1, 1),
                          reflectance=0.5, emission=[[0.0] * 3] * 16 + [[1.0] * 3])
    assert find_cavities(Solver(far, SolveOptions(corner_gather=False)).elements).empty


@pytest.mark.parametrize("a,b,c", [(1.0, 1.0, 0.01), (0.2, 0.25, 0.005), (0.6, 0.3, 0.01)])
def test_cover_factor_of_opposed_rectangles_is_the_catalogues(a, b, c):
    """cover_G's graded points against the catalogue at 20-100 sizes a gap."""
    from interleaved_radiosity.solver.geometry.elements import build_elements
    from interleaved_radiosity.solver.transport.gap import cover_G
    top = [(0, 0, c), (0, b, c), (a, b, c), (a, 0, c)]                 # facing down
    bottom = [(0, 0, 0), (a, 0, 0), (a, b, 0), (0, b, 0)]              # facing up
    el = build_elements(quads_to_arrays([top, bottom]).validated())
    g = cover_G(el, np.array([0]), np.array([1]))
    assert g[0] / (a * b) == pytest.approx(_parallel_rectangles(a, b, c), rel=1e-3)


def test_the_hierarchy_opens_the_slits_as_the_matrix_does():
    """The slit operator beside the hierarchy's product (one product, no rows)
    against the dense matrix's in-place rows, on the lamp box: the same cavity
    elements, the slits' shares within 3% of each other and of the catalogue,
    and the operator stays symmetric."""
    arr, first_lamp = lamp_box()
    opts = dict(method="gathering", corner_gather=False)
    d = Solver(arr, SolveOptions(storage="matrix", **opts))
    h = Solver(arr, SolveOptions(storage="hierarchy", **opts))
    # the ceiling cells over the lamp in both; the lamp's back too where the
    # links' rays found under FAILED of its slit (they are not the matrix's rays)
    assert d.slits["elements"] == 4 and h.slits["elements"] in (4, 8)
    el = h.elements
    rng = np.random.default_rng(0)
    x, y = rng.random(el.n), rng.random(el.n)
    assert x @ h.rows.times(y) == pytest.approx(y @ h.rows.times(x), rel=1e-9)     # symmetric
    want = 1 - _parallel_rectangles(0.2, 0.2, GAP)
    lamp = el.face >= first_lamp
    c = el.centroid
    over = np.flatnonzero(~lamp & (el.normal[:, 2] < 0) & (np.abs(c[:, 2] - 1) < 1e-9)
                          & (np.abs(c[:, 0] - 0.5) < 0.1) & (np.abs(c[:, 1] - 0.5) < 0.1))
    back = np.flatnonzero(lamp & (el.normal[:, 2] > 0))
    room = np.ones(el.n)
    room[over] = room[back] = 0
    for part in (over, back):
        e = np.zeros(el.n)
        e[part] = 1
        to_room = (room @ h.rows.times(e)) / el.area[part].sum()
        assert to_room == pytest.approx(want, rel=0.05), (to_room, want)


def test_the_float16_tiles_open_the_slits_as_the_dense_matrix(monkeypatch):
    from interleaved_radiosity.solver.transport.formfactor import FormFactors
    from interleaved_radiosity.solver.transport.packed import PackedMatrix
    arr, first_lamp = lamp_box()
    opts = SolveOptions(storage="matrix", method="gathering", corner_gather=False, closure_correction=False)
    d = Solver(arr, opts)
    monkeypatch.setattr(FormFactors, "fits_dense", lambda self: False)
    p = Solver(arr, opts)
    assert isinstance(p.rows, PackedMatrix)
    assert p.slits["elements"] == d.slits["elements"] == 4
    # m = 1 - S: float16's 2^-11 on the cover's 0.968 is 1.5% of the 0.032 left
    assert p.slits["share"] == pytest.approx(d.slits["share"], rel=0.02)
    el = d.elements
    Gd = d.rows.G.astype(np.float64)
    for i in np.flatnonzero(el.face >= first_lamp)[:4].tolist() + [44, 45]:
        np.testing.assert_allclose(p.rows.row(i), Gd[i], rtol=2e-3, atol=2e-3 * Gd[i].max())


def test_the_two_sides_of_a_lamp_are_no_cavity():
    """A two-sided lamp's back and front share a place with opposite normals:
    facing and parallel, but no gap between them (on the Cornell box their
    offset rounds to 1e-17 > 0, and a cover factor of 1 there took the lamp's
    rows over 1). Its lamp hangs 0.1 mm under the ceiling: cells over it are
    cavities, with the catalogue's factor to the lamp above them."""
    from interleaved_radiosity.solver.geometry.elements import build_elements
    from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
    from interleaved_radiosity.solver.transport.gap import cover_G
    el = build_elements(to_arrays(cornell_box(cell_size=0.05)).validated())
    cav = find_cavities(el)
    emits = el.emission.max(1) > 0
    assert len(cav.c) > 0 and not (emits[cav.c] & emits[cav.j]).any()
    f = cover_G(el, cav.c, cav.j) / el.area[cav.c]
    assert f.max() < 1.0 and f.max() == pytest.approx(_parallel_rectangles(*[np.sqrt(el.area[cav.c][np.argmax(f)])] * 2, 1e-4), rel=1e-3)


def test_the_references_solve_the_system_with_the_slits():
    """The p-error's references (the exact solve of a hierarchy bake's
    elements, and the tight hierarchy) take the slits as the bake does: without
    them, the Cornell box's hierarchy was 0.74% off its reference instead of
    0.47% (the slits' difference, not the hierarchy's)."""
    from interleaved_radiosity.solver.transport.formfactor import FormFactors
    from interleaved_radiosity.solver.transport.gap import open_slits_dense
    arr, _ = lamp_box()
    s = Solver(arr, SolveOptions(storage="hierarchy", method="gathering", corner_gather=False, reference=True,
                                 reference_kind="exact"))
    el = s.elements
    G = FormFactors(el, s.visibility, cache_memory_mb=0).dense()
    plain = s._exact(G.copy())
    assert open_slits_dense(G, el.area, find_cavities(el), el)[0] > 0
    with_slits = s._exact(G)
    np.testing.assert_allclose(s.reference, with_slits, rtol=1e-9)
    assert np.abs(s.reference - plain).max() > 1e-3 * np.abs(plain).max()
    t = Solver(arr, SolveOptions(storage="hierarchy", method="gathering", corner_gather=False, reference=True,
                                 reference_kind="hierarchy"))
    assert np.abs(t.reference - with_slits).max() < 0.2 * np.abs(t.reference - plain).max()
