"""Issue 13, "it must stay progressive": the preview before the links
(solve.py, transport/first_bounce.py), stopping the links, and the batched
sessions of the methods on storages without cheap rows (iterate/methods.py)."""
import threading

import numpy as np
import pytest

from interleaved_radiosity.solver.iterate import methods
from interleaved_radiosity.solver.iterate.error import perror_stats
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scenes import closed_box, cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver, solve
from interleaved_radiosity.solver.transport.dense import DenseMatrix
from interleaved_radiosity.solver.transport.first_bounce import _rowwise_search, emitter_bounce
from interleaved_radiosity.solver.transport.formfactor import FormFactors

from solver_helpers import random_dense_system

HIER = dict(storage="hierarchy", corner_gather=False)


@pytest.fixture(scope="module")
def box():
    """The Cornell box at 5 cm, its deferred hierarchy solver, and the exact
    first bounce of its emitters through the full matrix."""
    sc = to_arrays(cornell_box(cell_size=0.05))
    s = Solver(sc, SolveOptions(**HIER), defer=True)
    el = s.elements
    G = FormFactors(el, s.visibility, cache_memory_mb=0).dense().astype(np.float64)
    E = np.where(el.emission.max(1, keepdims=True) > 0, el.emission, 0.0)
    H1 = G @ E / el.area[:, None]
    return sc, s, G, H1


# ------------------------------------------------------------------ preview
def test_the_preview_comes_before_the_links(box):
    _, s, _, _ = box
    assert not s.built and not hasattr(s, "rows")
    r = s.result()
    assert r.stop_reason == "running" and r.stats["preview"] and r.stats["storage"] == "hierarchy"
    assert [h["kind"] for h in r.history] == ["preview"]
    assert r.history[0]["step"] == 0 and r.history[0]["shots"] == 0
    assert "links" not in r.timings and r.timings["preview"] > 0
    # the emitters have shot: the unshot is what the first bounce reflected
    assert 0 < r.history[0]["unshot"] < 1
    assert np.all(r.radiosity >= s.initial - 1e-12) and np.any(r.radiosity > s.initial)


def test_the_preview_first_bounce_against_the_full_matrix(box):
    """The first bounce without links against G E through the full matrix:
    the reflected power to 3%, and element by element on average to 15%."""
    _, s, _, H1 = box
    el = s.elements
    r = s.result()
    Bx = s.initial + el.reflectance * H1
    lit = H1.max(1) > 0
    A = el.area
    got = ((r.radiosity - s.initial) * A[:, None]).sum(0)
    want = ((Bx - s.initial) * A[:, None]).sum(0)
    assert np.allclose(got, want, rtol=0.03), (got, want)
    assert perror_stats(r.radiosity[lit], Bx[lit], A[lit])["all"]["mean"] < 0.15


def test_the_estimator_is_unbiased_over_seeds(box):
    """The average of many seeds converges on one estimate of the same kernel:
    the far field's sampling (TOP rays and SAMPLES draws) adds noise, no bias."""
    _, s, _, _ = box
    el = s.elements
    runs = np.array([emitter_bounce(el, s.visibility, seed=k) for k in range(6)])
    mean = runs.mean(0)
    lit = mean.max(1) > 0
    spread = np.abs(runs[:, lit] - mean[lit]).mean() / mean[lit].mean()
    assert spread < 0.2
    assert np.allclose(runs.sum((1, 2)), runs.sum((1, 2)).mean(), rtol=0.02)


def test_rowwise_search_matches_searchsorted():
    rng = np.random.default_rng(1)
    w = rng.random((50, 17)) * (rng.random((50, 17)) < 0.5)
    w[:, 3] += 0.1
    cw = np.cumsum(w, 1) / w.sum(1, keepdims=True)
    u = rng.random((50, 4))
    want = np.array([np.searchsorted(cw[i], u[i], side="right") for i in range(50)])
    assert np.array_equal(_rowwise_search(cw, u), want)


def test_deferred_and_blocking_bakes_agree(box):
    sc, _, _, _ = box
    a = solve(sc, SolveOptions(tolerance=1e-6, **HIER))
    s = Solver(sc, SolveOptions(tolerance=1e-6, **HIER), defer=True)
    assert s.build()
    s.advance()
    b = s.result()
    assert np.array_equal(a.radiosity, b.radiosity)
    assert [h["kind"] for h in b.history][0] == "start"     # the iteration's history, as before


def test_a_stop_during_the_links_leaves_the_preview():
    sc = to_arrays(cornell_box(cell_size=0.05))
    s = Solver(sc, SolveOptions(**HIER), defer=True)
    pv = s.result()
    rounds = []

    def progress(stats):
        rounds.append(stats["candidates"])
        return len(rounds) >= 3
    assert s.build(progress) is False
    assert len(rounds) == 3 and rounds[-1] > 0
    assert s.done() and s.advance() is True
    r = s.result(corners=True)
    assert r.stop_reason == "cancelled" and not s.built
    assert np.array_equal(r.radiosity, pv.radiosity) and r.corners is None
    assert [h["kind"] for h in r.history] == ["preview"]


def test_cancel_from_another_thread_stops_the_links():
    sc = to_arrays(cornell_box(cell_size=0.05))
    s = Solver(sc, SolveOptions(**HIER), defer=True)
    started = threading.Event()
    t = threading.Thread(target=lambda: s.build(lambda stats: started.set()))
    t.start()
    assert started.wait(60)
    s.cancel()
    t.join(30)
    assert not t.is_alive()
    assert s.result().stop_reason == "cancelled" and not s.built


def test_the_matrix_path_has_no_preview_bounce(cornell_arrays):
    s = Solver(cornell_arrays, SolveOptions(), defer=True)
    r = s.result()
    assert r.stats["storage"] == "matrix" and not r.stats["preview"]
    assert np.array_equal(r.radiosity, s.initial)
    s.build()
    assert s.result().history[0]["kind"] == "start"


# ------------------------------------------------------------- batched sessions
class NoEntries:
    """A dense storage that says its rows are dear: the methods batch on it."""
    whole = True
    entry_access = False

    def __init__(self, rows):
        self.rows = rows
        self.row_calls = 0

    def times(self, X):
        return self.rows.times(X)

    def row(self, i):
        self.row_calls += 1
        return self.rows.row(i)


def _residual(st, F):
    PF = lambda x: st.rho * (F @ x)
    return st.E + PF(st.B) - st.B, PF(st.U) - st.K, PF(st.U)


@pytest.mark.parametrize("method", ["shooting", "interleaved", "overshooting", "auto_balance"])
def test_batched_sessions_keep_the_bookkeeping_exact(method):
    """After any batched session E + P F B - B = P F U - K, with 0 <= K <= P F U
    (docs/solver.md), and no row is ever asked for."""
    A, F, rho, E = random_dense_system(np.random.default_rng(11), 40)
    rows = NoEntries(DenseMatrix.from_factors(F, A))
    st = methods.State(rows, A, rho, E)
    gen = methods.auto_balance(st, 7, 3) if method == "auto_balance" else methods.make_steps(method, st, 7, 3)
    kinds = []
    for _ in range(30):
        kinds.append(next(gen))
        r, pfu_k, pfu = _residual(st, F)
        assert np.allclose(r, pfu_k, atol=1e-9)
        if method != "overshooting":
            assert np.all(st.K >= -1e-12) and np.all(st.K <= pfu + 1e-9)
    assert rows.row_calls == 0
    assert all(isinstance(k, tuple) for k in kinds)
    assert st.shots == sum(c for k, c in kinds if k == "shot")
    assert st.gathers == sum(c for k, c in kinds if k == "gather")
    if method in ("interleaved", "auto_balance"):
        assert st.gathers > 0


def test_a_batched_shot_of_one_is_a_shot():
    A, F, rho, E = random_dense_system(np.random.default_rng(4), 25)
    a = methods.State(DenseMatrix.from_factors(F, A), A, rho, E)
    b = methods.State(NoEntries(DenseMatrix.from_factors(F, A)), A, rho, E)
    for st in (a, b):
        st.K[:] = 0.01          # the credit is spent the same way
    for _ in range(5):
        i = a.shooter()
        a.shoot(i)
        b.shoot_many([i])
    assert np.allclose(a.B, b.B) and np.allclose(a.U, b.U) and np.allclose(a.K, b.K)
    assert np.allclose(a.ffa, b.ffa) and a.shots == b.shots


def test_a_batched_session_covers_its_shooters_form_factors():
    A, F, rho, E = random_dense_system(np.random.default_rng(9), 30)
    st = methods.State(NoEntries(DenseMatrix.from_factors(F, A)), A, rho, E)
    gen = methods.shoot_session(st, 6)
    next(gen)
    with pytest.raises(StopIteration) as stop:
        next(gen)
    idx = stop.value.value
    assert len(idx) == len(set(idx.tolist())) <= 6
    assert np.allclose(st.ffa, F[:, idx].sum(1))


@pytest.mark.parametrize("method", ["interleaved", "shooting"])
def test_batched_methods_converge_on_the_dense_system(method):
    A, F, rho, E = random_dense_system(np.random.default_rng(2), 60)
    st = methods.State(NoEntries(DenseMatrix.from_factors(F, A)), A, rho, E)
    gen = methods.make_steps(method, st, 10, 5)
    for _ in range(2000):
        next(gen)
        if st.unshot_fraction() < 1e-10:
            break
    assert np.allclose(st.B, methods.exact(F, rho, E), rtol=1e-6, atol=1e-9)


def test_the_matrix_path_is_not_batched():
    A, F, rho, E = random_dense_system(np.random.default_rng(2), 20)
    st = methods.State(DenseMatrix.from_factors(F, A), A, rho, E)
    assert not st.batched
    gen = methods.interleaved(st, 4, 2)
    assert [next(gen) for _ in range(6)] == ["shot"] * 4 + ["gather"] * 2


@pytest.mark.parametrize("method", ["interleaved", "shooting"])
def test_batched_on_the_hierarchy_agree_with_the_dense_exact_solve(box, method):
    sc, _, _, _ = box
    s = Solver(sc, SolveOptions(method=method, reference=True, tolerance=1e-6, max_steps=10**7, **HIER))
    s.advance()
    r = s.result()
    assert r.converged and s.rows.rows_computed == 0
    assert r.perror["all"]["mean"] < 0.01, r.perror["all"]
    assert r.stats["shots"] > 0


def test_batched_furnace_on_the_hierarchy():
    """Closed box, uniform emission: interleaving on links conserves energy, B = E / (1 - rho)."""
    rho = 0.8
    sc = to_arrays(closed_box(cells=8, reflectance=rho), two_sided_emitters=False)
    r = solve(sc, SolveOptions(method="interleaved", tolerance=1e-9, max_steps=10**8, **HIER))
    assert r.stats["closed"] and r.converged
    assert np.allclose(r.radiosity, r.elements.emission / (1 - rho), rtol=1e-6)


def test_the_compiled_selection_casts_the_numpy_rays(box):
    """numba's one-pass selection and the numpy chunks: the same clusters, the
    same draws, the same first bounce (RADIOSITY_NO_JIT runs the numpy one)."""
    from interleaved_radiosity.solver.transport import first_bounce, kernels
    assert (first_bounce._select_compiled is not None) == kernels.AVAILABLE   # else compiled=True is numpy
    _, s, _, _ = box
    a = emitter_bounce(s.elements, s.visibility, compiled=False)
    b = emitter_bounce(s.elements, s.visibility, compiled=True)
    assert np.allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(a).max())


def test_the_first_bounce_in_chunks_on_two_threads_is_the_one_thread_bounce(box, monkeypatch):
    """The receivers' chunks run on the visibility pool's threads in any order:
    every chunk's rows and draws are its own, so small chunks on two threads
    give bit for bit the one-thread numbers."""
    from interleaved_radiosity.solver.geometry.visibility import Visibility
    from interleaved_radiosity.solver.transport import first_bounce
    _, s, _, _ = box
    tri = s.elements.input_vertices[s.elements.input_triangles]
    one, two = Visibility(tri, threads=1), Visibility(tri, threads=2)
    a = emitter_bounce(s.elements, one)
    monkeypatch.setattr(first_bounce, "CHUNK", 37)
    b = emitter_bounce(s.elements, two)
    assert two._pool is not None and two.rays_cast == one.rays_cast > 0
    np.testing.assert_array_equal(a, b)


def test_a_stop_during_the_element_pairs_leaves_the_preview(monkeypatch):
    """The links' last stage, the element pairs' form factors, asks the same
    stop check between batches: a stop there keeps the preview too."""
    from interleaved_radiosity.solver.hierarchy import links
    monkeypatch.setattr(links, "PAIR_CHUNK", 256)           # many batches on a small box
    sc = to_arrays(cornell_box(cell_size=0.05))
    s = Solver(sc, SolveOptions(**HIER), defer=True)
    pv = s.result()
    seen = {"pairs": False}
    orig = links.element_pairs

    def spy(ff, a, b, stop=None, **kw):
        seen["pairs"] = True
        return orig(ff, a, b, stop=stop, **kw)
    monkeypatch.setattr(links, "element_pairs", spy)
    assert s.build(lambda stats: seen["pairs"]) is False     # stop once the element pairs began
    assert seen["pairs"] and not s.built
    r = s.result()
    assert r.stop_reason == "cancelled" and np.array_equal(r.radiosity, pv.radiosity)
